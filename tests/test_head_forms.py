"""Head forms of the hypernetwork (dense, lowrank, chunked), their checkpoints and export, and the two
training options against run-to-run swing (--ema, --task-loss-norm), on tiny synthetic data."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from tenet.checkpoint import load_checkpoint, random_checkpoint, resave_checkpoint, save_checkpoint
from tenet.data.store import Demos
from tenet.errors import TenetError
from tenet.hypernet import HEAD_FORMS, HyperConfig, TeNet, base_std
from tenet.policy import PolicySpec, batched_forward
from tenet.pretrained import SHIPPED, default_checkpoint_path

MT50 = PolicySpec(obs_dim=39, act_dim=4)  # 39-256-128-4: 43,652 generated parameters
SMALL = PolicySpec(obs_dim=6, act_dim=2, hidden=(16, 8))  # 266 parameters
FORMS = {  # small settings: every lowrank layer kind (factored and dense), several chunks, the last truncated
    "dense": {},
    "lowrank": {"head": "lowrank", "head_rank": 3},
    "chunked": {"head": "chunked", "head_chunk": 50, "chunk_embed_dim": 5, "head_hidden": 12},
}


def expected_head_params(spec: PolicySpec, cfg: HyperConfig) -> int:
    """The head's size, written out from the docstring of tenet/hypernet.py."""
    c = cfg.cond_dim
    if cfg.head == "dense":
        return c * spec.param_count
    if cfg.head == "lowrank":
        total = 0
        for out, inp in spec.layer_shapes():
            r = cfg.head_rank
            factors = (c + 1) * (out * r + r * inp)  # U and V generators with their u0, v0
            total += (factors if r * (out + inp) < out * inp else c * out * inp) + c * out
        return total
    chunks = math.ceil(spec.param_count / cfg.head_chunk)
    return (chunks * cfg.chunk_embed_dim + (c + cfg.chunk_embed_dim + 1) * cfg.head_hidden
            + (cfg.head_hidden + 1) * cfg.head_chunk)


def unit_rows(k: int, d: int, seed: int = 0) -> torch.Tensor:
    return torch.nn.functional.normalize(torch.randn(k, d, generator=torch.Generator().manual_seed(seed)), dim=-1)


# ---- shapes, sizes, initialisation, gradients ------------------------------------------------------

@pytest.mark.parametrize("form", list(FORMS))
def test_parameter_count_and_output_shape(form):
    torch.manual_seed(0)
    cfg = HyperConfig(embed_dim=32, cond_dim=16, **FORMS[form])
    model = TeNet(SMALL, cfg)
    assert model.head_param_count() == expected_head_params(SMALL, cfg)
    theta, log_std = model(unit_rows(3, 32))
    assert theta.shape == (3, SMALL.param_count) and log_std.shape == (3, SMALL.act_dim)
    assert torch.isfinite(theta).all()


def test_mt50_sizes_at_the_defaults():
    """The numbers quoted in the help and the report: lowrank and chunked are 4-5x smaller than dense."""
    sizes = {}
    for form in HEAD_FORMS:
        with torch.device("meta"):
            model = TeNet(MT50, HyperConfig(embed_dim=384, head=form))
        sizes[form] = model.head_param_count()
        assert sizes[form] == expected_head_params(MT50, model.cfg)
    assert sizes == {"dense": 2_793_728, "lowrank": 763_760, "chunked": 560_768}


@pytest.mark.parametrize("form", list(FORMS))
def test_offsets_start_at_offset_scale_times_the_base_std_of_each_layer(form):
    torch.manual_seed(0)
    model = TeNet(MT50, HyperConfig(embed_dim=32, cond_dim=64, offset_scale=0.1, head=form))  # default sizes
    with torch.no_grad():
        theta, _ = model(unit_rows(16, 32))
        offset, start = theta - model.base, 0
    for out, inp in MT50.layer_shapes():
        n = out * inp + out
        ratio = float(offset[:, start : start + n].std()) / base_std(inp)
        assert 0.08 < ratio < 0.12, (form, out, inp, ratio)
        start += n
    assert not torch.allclose(theta[0], theta[1])  # the offset depends on the sentence


@pytest.mark.parametrize("form", list(FORMS))
def test_gradient_reaches_every_factor_and_chunk_embedding(form):
    torch.manual_seed(0)
    model = TeNet(SMALL, HyperConfig(embed_dim=32, cond_dim=16, **FORMS[form]))
    theta, log_std = model(unit_rows(3, 32))
    x, y = torch.randn(3, 32, SMALL.obs_dim), torch.rand(3, 32, SMALL.act_dim) * 2 - 1
    ((batched_forward(SMALL, theta, x) - y).pow(2).mean() + log_std.mean()).backward()
    named = dict(model.head.named_parameters())
    for name, p in named.items():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
        # not one lucky entry: most entries learn (a ReLU unit of the chunk generator idle on all 18
        # (task, chunk) inputs of this batch passes none: 2 of its 12 here)
        assert (p.grad != 0).float().mean() > 0.75, name
    if form == "chunked":
        assert named["embeddings"].shape[0] == 6  # 266 = 5 x 50 + 16: six chunks, the last truncated
        assert (named["embeddings"].grad.abs().sum(1) > 0).all()  # every chunk embedding
    if form == "lowrank":
        kinds = sorted(name.split(".")[2] for name in named if name.endswith("weight"))
        assert kinds == ["b", "b", "b", "u", "u", "v", "v", "w"]  # 2 factored layers, the 2 x 8 output one dense


# ---- checkpoints --------------------------------------------------------------------------------

def make_model(form: str, head_dtype: str = "float32", seed: int = 0, spec: PolicySpec = MT50,
               cond_dim: int = 16) -> TeNet:
    torch.manual_seed(seed)
    model = TeNet(spec, HyperConfig(embed_dim=32, cond_dim=cond_dim, head_dtype=head_dtype, **FORMS[form]))
    with torch.no_grad():  # a trained-looking head: offsets far from their init
        for p in model.head.parameters():
            p.add_(0.05 * torch.randn_like(p))
    model.round_head_to_storage()
    return model


def save(model: TeNet, path: Path) -> Path:
    rng = np.random.default_rng(0)
    dim = model.spec.obs_dim
    save_checkpoint(path, model, suite="mt10", encoder="minilm", pooling="mean",
                    obs_mean=rng.normal(size=dim).astype(np.float32),
                    obs_std=rng.uniform(0.5, 2.0, size=dim).astype(np.float32),
                    train_texts=["task a", "task b"], train_text_tasks=["a", "b"],
                    train_embeddings=unit_rows(2, model.cfg.embed_dim).numpy(), command="test")
    return path


@pytest.mark.parametrize("head_dtype", ["float32", "float16"])
@pytest.mark.parametrize("form", list(FORMS))
def test_round_trip_through_safetensors_and_the_export_path(form, head_dtype, tmp_path):
    from tenet.codegen.instantiate import instantiate, load

    model = make_model(form, head_dtype)
    path = save(model, tmp_path / f"{form}-{head_dtype}.safetensors")
    with safe_open(str(path), framework="pt") as f:
        config = json.loads(f.metadata()["tenet_config"])
        dtypes = {k: f.get_slice(k).get_dtype() for k in f.keys()}
    assert config["hyper_config"] == model.cfg.to_dict() and config["format_version"] == 3
    head = [k for k in dtypes if k.startswith("model.head.")]
    assert head and all(dtypes[k] == ("F16" if head_dtype == "float16" else "F32") for k in head)
    assert dtypes["train_embeddings"] == "F16"  # they only rank sentences
    assert all(dtypes[k] == "F32" for k in dtypes if k not in head and k != "train_embeddings")

    ckpt = load(path)
    assert ckpt.model.cfg == model.cfg
    loaded = {k: v for k, v in ckpt.model.state_dict().items()}
    assert loaded.keys() == model.state_dict().keys()
    assert all(torch.equal(loaded[k], v) for k, v in model.state_dict().items())  # float16: rounded before save
    z = unit_rows(3, 32, seed=1)
    with torch.no_grad():
        reference = model(z)[0].numpy()  # TeNet.forward of the model that was saved
    assert np.array_equal(ckpt.instantiate(z.numpy()), reference)
    for k in range(3):  # tenet-export's path: checkpoint + one embedding -> the flat float32 policy
        policy = instantiate(ckpt, f"sentence {k}", embedding=z[k].numpy())
        with torch.no_grad():
            alone = model(z[k : k + 1])[0][0].numpy()  # one row, as export runs it: the very same floats
        assert policy.flat.dtype == np.float32 and np.array_equal(policy.flat, alone)
        assert np.allclose(policy.flat, reference[k], rtol=0, atol=1e-6)  # a batch of 3 may sum in another order


@pytest.mark.parametrize("form", list(FORMS))
def test_float16_halves_the_head_bytes_and_the_small_forms_shrink_the_file(form, tmp_path):
    size = {dt: save(make_model(form, dt, cond_dim=64), tmp_path / f"{form}-{dt}.safetensors").stat().st_size
            for dt in ("float32", "float16")}
    head_bytes = make_model(form, cond_dim=64).head_bytes()
    assert abs((size["float32"] - size["float16"]) - head_bytes / 2) < 1024  # only the head is stored in float16
    if form != "dense":
        dense = make_model("dense", cond_dim=64).head_bytes()
        assert head_bytes < 0.25 * dense


def rewrite(path: Path, out: Path, tensors=None, config=None) -> Path:
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
        data = {k: f.get_tensor(k) for k in f.keys()}
    cfg = json.loads(meta["tenet_config"])
    if tensors:
        data = tensors(data)
    if config:
        config(cfg)
    save_file(data, str(out), metadata={"tenet_config": json.dumps(cfg)})
    return out


def refused(path: Path, match: str) -> str:
    with pytest.raises(TenetError, match=match) as info:
        load_checkpoint(path)
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("form,tensor", [
    ("dense", "model.head.weight"),
    ("lowrank", "model.head.layers.0.u.weight"),
    ("lowrank", "model.head.layers.1.v.bias"),
    ("chunked", "model.head.embeddings"),
    ("chunked", "model.head.out.weight"),
])
def test_wrong_sized_head_tensor_is_refused_in_one_line(form, tensor, tmp_path):
    good = save(make_model(form, spec=SMALL), tmp_path / "good.safetensors")
    load_checkpoint(good)

    def shrink(data):
        data[tensor] = data[tensor][:-1].contiguous()
        return data

    message = refused(rewrite(good, tmp_path / "bad.safetensors", tensors=shrink), "damaged")
    assert tensor in message


@pytest.mark.parametrize("form,key,value,match", [
    ("lowrank", "head_rank", 4, "damaged"),  # the factors in the file are rank 3
    ("chunked", "head_chunk", 60, "damaged"),
    ("chunked", "chunk_embed_dim", 6, "damaged"),
    ("chunked", "head_hidden", 0, "head_hidden must be a positive integer"),
    ("lowrank", "head_rank", 2.5, "head_rank must be a positive integer"),
    ("lowrank", "head", "sparse", "hyper_config head 'sparse'"),
    ("dense", "head", "lowrank", "damaged"),  # the config says lowrank, the file holds a dense head
])
def test_config_that_disagrees_with_the_head_is_refused(form, key, value, match, tmp_path):
    good = save(make_model(form, spec=SMALL), tmp_path / "good.safetensors")

    def edit(cfg):
        cfg["hyper_config"][key] = value
        cfg["format_version"] = 3

    refused(rewrite(good, tmp_path / "bad.safetensors", config=edit), match)


def test_a_new_head_form_needs_format_version_2(tmp_path):
    good = save(make_model("chunked", spec=SMALL), tmp_path / "good.safetensors")
    refused(rewrite(good, tmp_path / "v1.safetensors", config=lambda cfg: cfg.update(format_version=1)),
            "chunked head in a format_version 1")
    refused(rewrite(good, tmp_path / "v4.safetensors", config=lambda cfg: cfg.update(format_version=4)),
            "newer than this TeNet")
    # version 2 stored the training embeddings in float32: a v2 file holding float16 ones is damaged
    refused(rewrite(good, tmp_path / "v2.safetensors", config=lambda cfg: cfg.update(format_version=2)),
            "train_embeddings is F16")


def test_random_checkpoint_takes_a_head_form(tmp_path):
    path = random_checkpoint(tmp_path / "lr.safetensors", cond_dim=8, head="lowrank", head_rank=4)
    ckpt = load_checkpoint(path)
    assert ckpt.model.cfg.head == "lowrank" and ckpt.model.cfg.head_rank == 4
    assert ckpt.instantiate(ckpt.train_embeddings).shape == (4, MT50.param_count)


def test_dense_config_reads_as_before_head_forms():
    """No new key in a dense config: a default checkpoint is byte-identical to one written before."""
    d = HyperConfig(embed_dim=384).to_dict()
    assert sorted(d) == ["cond_dim", "embed_dim", "head_dtype", "log_std_max", "log_std_min", "offset_scale",
                         "proj_hidden", "quantity_dim"]
    assert HyperConfig.from_dict(d) == HyperConfig(embed_dim=384)
    lowrank = HyperConfig(embed_dim=384, head="lowrank", head_rank=8)
    assert {"head", "head_rank"} <= set(lowrank.to_dict()) and "head_chunk" not in lowrank.to_dict()
    assert HyperConfig.from_dict(lowrank.to_dict()) == lowrank


@pytest.mark.parametrize("name", [n for n in SHIPPED if "expert" not in n])
def test_shipped_checkpoints_load_as_dense_and_instantiate_as_before(name, tmp_path):
    """Checkpoints from before head forms: dense, and theta = base + H g(z) computed from the raw tensors
    (not through TeNet) is what instantiate gives; re-saving reproduces their tensors (the training embeddings
    now in float16) and config."""
    from tenet.quantities import sentence_features

    path = default_checkpoint_path(name)
    if not path.is_file():
        pytest.skip(f"shipped checkpoint {name} not installed")
    ckpt = load_checkpoint(path)
    with safe_open(str(path), framework="pt") as f:
        original = {k: f.get_tensor(k) for k in f.keys()}
        stored = json.loads(f.metadata()["tenet_config"])
    raw = {k: v.float() for k, v in original.items()}
    assert ckpt.model.cfg.head == "dense" and "head" not in stored["hyper_config"]
    assert ckpt.model.cfg.to_dict() == {"quantity_dim": 0, **stored["hyper_config"]}
    z = torch.from_numpy(ckpt.train_embeddings[:8])
    texts = ckpt.train_texts[:8]
    if ckpt.model.cfg.quantity_dim:
        z = torch.cat([z, torch.from_numpy(sentence_features(texts, ckpt.quantity_slots))], dim=-1)
    h = torch.relu(z @ raw["model.projection.0.weight"].T + raw["model.projection.0.bias"])
    h = h @ raw["model.projection.2.weight"].T + raw["model.projection.2.bias"]
    c = torch.nn.functional.layer_norm(h, (h.shape[-1],), raw["model.projection.3.weight"],
                                       raw["model.projection.3.bias"])
    theta = raw["model.base"] + c @ raw["model.head.weight"].T
    ours = ckpt.instantiate(ckpt.train_embeddings[:8], texts)
    assert np.allclose(ours, theta.numpy(), rtol=1e-5, atol=1e-6)  # float32 sums: other order per CPU

    again = tmp_path / "again.safetensors"
    resave_checkpoint(ckpt, again)
    with safe_open(str(again), framework="pt") as f:
        resaved = json.loads(f.metadata()["tenet_config"])
        assert set(f.keys()) == set(original)
        assert all(torch.equal(f.get_tensor(k), original[k]) for k in original if k != "train_embeddings")
        assert torch.equal(f.get_tensor("train_embeddings"), original["train_embeddings"].half())
    assert resaved["hyper_config"] == ckpt.model.cfg.to_dict() and resaved["format_version"] == 3
    assert {k: v for k, v in resaved.items() if k not in ("format_version", "hyper_config")} == \
        {k: v for k, v in stored.items() if k not in ("format_version", "hyper_config")}
    reloaded = load_checkpoint(again)
    assert np.abs(reloaded.train_embeddings - ckpt.train_embeddings).max() < 1e-3  # unit vectors in float16


# ---- training: EMA and per-task loss normalisation -------------------------------------------------

class FakeEncoder:
    """A deterministic stand-in for the text encoder: a unit vector per sentence, from its hash."""

    id, pooling, dim = "fake", "mean", 16

    def embed(self, texts, prog=""):
        rows = []
        for t in texts:
            seed = int(hashlib.sha256(t.encode()).hexdigest()[:8], 16)
            z = np.random.default_rng(seed).normal(size=self.dim)
            rows.append(z / np.linalg.norm(z))
        return np.asarray(rows, np.float32)


TASKS = ["easy", "medium", "hard"]
SUITE = SimpleNamespace(name="synthetic", obs_dim=6, act_dim=2, metric="success",
                        descriptions=lambda task, level: [f"do the {task} thing", f"please, {task}"])


def synthetic_demos() -> Demos:
    """Three tasks, each a different smooth map of the state; the harder ones larger, with noisier labels."""
    rng = np.random.default_rng(0)
    obs, label, task = [], [], []
    for k in range(len(TASKS)):
        x = rng.normal(size=(200, 6)).astype(np.float32)
        y = (0.2 + 0.3 * k) * np.tanh(0.5 * x @ rng.normal(size=(6, 2))) + 0.2 * k * rng.normal(size=(200, 2))
        obs.append(x)
        label.append(np.clip(y, -1, 1).astype(np.float32))
        task.append(np.full(200, k))
    label_arr = np.concatenate(label)
    task_arr = np.concatenate(task).astype(np.int64)
    return Demos(obs=np.concatenate(obs), label=label_arr, action=label_arr, task_index=task_arr,
                 episode_index=task_arr.copy(), task_names=list(TASKS), success_rate={})


def train_tiny(tmp_path: Path, name: str, **options) -> Path:
    from tenet.train import TrainConfig, fit

    args = TrainConfig(suite="synthetic", steps=50, hidden="16", cond_dim=8, tasks_per_step=3, batch_per_task=32,
                       lr=3e-3, eval_every=0, progress=False, **options)
    return fit(args, "test", SUITE, list(TASKS), FakeEncoder(), synthetic_demos(), tmp_path / f"{name}.safetensors")


def model_tensors(path: Path) -> dict[str, torch.Tensor]:
    with safe_open(str(path), framework="pt") as f:
        return {k[len("model."):]: f.get_tensor(k) for k in f.keys() if k.startswith("model.")}


def config_of(path: Path) -> dict:
    with safe_open(str(path), framework="pt") as f:
        return json.loads(f.metadata()["tenet_config"])


@pytest.mark.parametrize("form", ["dense", "chunked"])
def test_ema_differs_from_raw_during_training_and_is_what_the_checkpoint_holds(form, tmp_path, monkeypatch):
    from tenet import train

    head = {"head": form, "head_chunk": 64, "chunk_embed_dim": 4, "head_hidden": 16} if form == "chunked" else {}
    raw_only = train_tiny(tmp_path, "raw", **head)

    seen: list[tuple[dict, dict]] = []
    update = train.Polyak.update

    def recording(self, model):
        update(self, model)
        seen.append(({k: v.detach().clone() for k, v in model.state_dict().items()},
                     {k: v.detach().clone() for k, v in self.model.state_dict().items()}))

    monkeypatch.setattr(train.Polyak, "update", recording)
    averaged = train_tiny(tmp_path, "ema", ema=0.9, **head)
    assert len(seen) == 50
    for raw, avg in seen[5::10]:  # during training the average trails the raw weights
        assert not torch.equal(raw["head.weight" if form == "dense" else "head.embeddings"],
                               avg["head.weight" if form == "dense" else "head.embeddings"])
    final_raw, final_avg = seen[-1]
    saved = model_tensors(averaged)
    assert saved.keys() == final_avg.keys()
    assert all(torch.equal(saved[k], final_avg[k]) for k in saved)  # the checkpoint holds the average...
    assert not all(torch.equal(saved[k], final_raw[k]) for k in saved)  # ...not the raw weights
    plain = model_tensors(raw_only)  # averaging does not touch the training itself: same seed, same raw path
    assert all(torch.equal(plain[k], final_raw[k]) for k in plain)
    assert config_of(averaged)["train_args"]["ema"] == 0.9 and config_of(raw_only)["train_args"]["ema"] == 0.0


def test_polyak_follows_the_raw_weights_early_then_averages():
    from tenet.train import Polyak

    model = torch.nn.Linear(2, 1)
    avg = Polyak(model, decay=0.99)
    with torch.no_grad():
        model.weight.fill_(1.0)
    before = avg.model.weight.clone()
    avg.update(model)  # decay_1 = min(0.99, 2 / 11)
    assert torch.allclose(avg.model.weight, before * 2 / 11 + 9 / 11)
    assert not avg.model.weight.requires_grad
    for _ in range(2000):
        avg.update(model)
    assert torch.allclose(avg.model.weight, model.weight)


def test_task_loss_scale_weights_each_task_by_its_running_rmse():
    from tenet.train import TaskLossScale

    scale = TaskLossScale(3, decay=0.5)
    scale.update(np.array([0, 2]), np.array([0.04, 0.25]))  # first sight: taken as is
    assert np.isnan(scale.rmse()[1]) and np.allclose(scale.rmse()[[0, 2]], [0.2, 0.5])
    r_mean = 0.35
    assert torch.allclose(scale.weights(np.array([0, 2])), torch.tensor([1 / (0.2 * r_mean), 1 / (0.5 * r_mean)]))
    scale.update(np.array([0]), np.array([0.16]))  # then an EMA
    assert np.isclose(scale.rmse()[0], math.sqrt(0.10))


def test_per_task_normalisation_changes_the_weights_and_still_learns(tmp_path):
    plain = train_tiny(tmp_path, "plain")
    normed = train_tiny(tmp_path, "normed", task_loss_norm="running")
    metrics = config_of(normed)["metrics"]
    history = metrics["history"]
    assert history[-1]["loss/mse"] < 0.8 * history[0]["loss/mse"]
    rmse = metrics["task_loss_rmse"]
    assert sorted(rmse) == sorted(TASKS) and rmse["easy"] < rmse["medium"] < rmse["hard"]  # so their weights differ
    assert "task_loss_rmse" not in config_of(plain)["metrics"]
    assert config_of(normed)["train_args"]["task_loss_norm"] == "running"
    a, b = model_tensors(plain), model_tensors(normed)
    assert not torch.equal(a["head.weight"], b["head.weight"])


def test_new_training_options_parse_and_bad_values_are_refused():
    from tenet.cli.options import from_namespace
    from tenet.cli.train import build_parser
    from tenet.train import TrainConfig, check_config

    argv = ["--head", "lowrank", "--head-rank", "8", "--head-chunk", "512", "--chunk-embed-dim", "32",
            "--head-hidden", "128", "--ema", "0.999", "--task-loss-norm", "running"]
    config = from_namespace(TrainConfig, build_parser().parse_args(argv))
    assert (config.head, config.head_rank, config.head_chunk, config.chunk_embed_dim, config.head_hidden,
            config.ema, config.task_loss_norm) == ("lowrank", 8, 512, 32, 128, 0.999, "running")
    check_config(config)
    default = from_namespace(TrainConfig, build_parser().parse_args([]))
    assert (default.head, default.ema, default.task_loss_norm) == ("dense", 0.0, "none")
    for bad, match in (({"ema": 1.0}, "--ema"), ({"ema": -0.1}, "--ema"), ({"head_rank": 0}, "--head-rank"),
                       ({"task_loss_norm": "running", "beta_nll": 0.5}, "choose one")):
        with pytest.raises(TenetError, match=match):
            check_config(TrainConfig(**bad))
