"""Training the baselines on tenet-train's demos: config -> data -> model -> loop -> save.

Data: the very datasets tenet-train reads (tenet.data.collect.load_demos with the same suite,
episodes, DART, expert and data seed), as episodes with returns-to-go (data.py); the observation
normaliser of tenet-train (tenet.train.observation_normaliser, training states only).

DT / Prompt-DT: each step draws `tasks_per_step` tasks and `batch_per_task` end steps of each
task's demonstrations; every window of up to K steps before an end step is one sample (with, for
Prompt-DT, the prompt of a random demonstration of the same task), and the loss is the mean
squared error between the predicted and the expert's label action over the window's valid steps.
Prompt-DT-HN: per drawn task one prompt and `batch_per_task` states; the hypernetwork generates the
task's policy once and its mean action regresses the label (MSE), batched by task as tenet-train.
AdamW, linear warm-up then cosine decay (tenet.train.lr_at), gradient clipping as DT.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from tenet.baselines.checkpoint import save_baseline
from tenet.baselines.data import Episodes, Normaliser, demo_episodes, prompt_bank, rtg_scale, sample_prompts, windows
from tenet.baselines.dt import SIZES, DTConfig, param_count
from tenet.baselines.models import build, label
from tenet.baselines.options import PROG, BaselineTrainConfig
from tenet.baselines.prompt_dt_hn import COND_DIM, HNConfig
from tenet.errors import TenetError
from tenet.experts import expert_tag
from tenet.paths import check_output_path
from tenet.policy import batched_forward
from tenet.suites import Suite, get_suite
from tenet.train import lr_at, observation_normaliser, parse_hidden

DEFAULT_BATCH = {"dt": 16, "prompt-dt": 16, "prompt-dt-hn": 256}  # windows (Prompt-DT's 16) / states (tenet-train's)
DEFAULT_LR = {"dt": 1e-4, "prompt-dt": 1e-4, "prompt-dt-hn": 1e-3}  # Prompt-DT's / tenet-train's


def size_name(config: BaselineTrainConfig) -> str:
    """s / m / l (dt, prompt-dt), default (prompt-dt-hn), or custom where a flag changed a part."""
    hn = config.method == "prompt-dt-hn"
    changed = bool(config.n_layer or config.n_head or config.n_embd)
    if hn:
        changed = changed or (config.cond_dim, parse_hidden(config.hidden)) != (COND_DIM, HNConfig.hidden)
    if changed:
        return "custom"
    return "default" if hn else config.size


def model_config(config: BaselineTrainConfig, suite: Suite) -> DTConfig | HNConfig:
    """The model's shapes from the options and the suite's dimensions and horizon."""
    dims = {"obs_dim": suite.obs_dim, "act_dim": suite.act_dim, "max_ep_len": suite.max_steps}
    if config.method == "prompt-dt-hn":
        encoder = {k: v for k, v in (("n_layer", config.n_layer), ("n_head", config.n_head),
                                     ("n_embd", config.n_embd)) if v}  # the rest: HNConfig's defaults
        return HNConfig(**dims, **encoder, prompt_steps=config.prompt_steps, prompt_episodes=config.prompt_episodes,
                        dropout=float(config.dropout), hidden=parse_hidden(config.hidden), cond_dim=config.cond_dim)
    n_layer, n_head, n_embd = SIZES[config.size]
    prompted = config.method == "prompt-dt"
    return DTConfig(**dims, context=config.context, n_layer=config.n_layer or n_layer, n_head=config.n_head or n_head,
                    n_embd=config.n_embd or n_embd, dropout=float(config.dropout),
                    prompt_steps=config.prompt_steps if prompted else 0,
                    prompt_episodes=config.prompt_episodes if prompted else 0)


def plan(config: BaselineTrainConfig) -> tuple[Suite, list[str], Path, DTConfig | HNConfig]:
    """Suite, tasks, output path and model shapes, all checked before any data is touched."""
    suite = get_suite(config.suite)
    expert_tag(suite, config.expert)  # an expert the suite does not offer fails before any collection
    tasks = list(suite.train_tasks)
    if config.tasks:
        tasks = [t.strip() for t in config.tasks.split(",") if t.strip()]
        for t in tasks:
            suite.check_task(t)
    out = Path(config.out or f"runs/{config.method}-{size_name(config)}-{suite.name}-s{config.seed}.safetensors")
    if not config.out:
        out.parent.mkdir(parents=True, exist_ok=True)
    return suite, tasks, check_output_path(out, "--out"), model_config(config, suite)


def train_baseline(config: BaselineTrainConfig, command: str) -> Path:
    if config.device == "cuda" and not torch.cuda.is_available():
        raise TenetError(f"--device cuda: torch {torch.__version__} sees no CUDA GPU here (use --device cpu)")
    suite, tasks, out, cfg = plan(config)
    ep, data_info = demo_episodes(suite, tasks, config.episodes, config.dart, config.data_seed, config.expert,
                                  config.workers, config.progress)
    empty = [t for k, t in enumerate(tasks) if len(ep.episodes_of(k)) == 0]
    if empty:
        raise TenetError(f"no successful expert demonstration for {', '.join(empty[:5])}")
    return fit(config, command, suite, tasks, cfg, ep, data_info, out)


def fit(config: BaselineTrainConfig, command: str, suite: Suite, tasks: list[str], cfg: DTConfig | HNConfig,
        ep: Episodes, data_info: dict, out: Path) -> Path:
    """Fit a fresh baseline to `ep` and save it."""
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    method = config.method
    obs_mean, obs_std = observation_normaliser(ep.obs)
    norm = Normaliser(obs_mean=obs_mean, obs_std=obs_std, rtg_scale=rtg_scale(ep))
    targets = {t: float(ep.initial_returns(k).max()) for k, t in enumerate(tasks)}  # the best demo's R_0
    rows_of_task = [ep.rows_of(k) for k in range(len(tasks))]
    batch = config.batch_per_task or DEFAULT_BATCH[method]
    lr = config.lr or DEFAULT_LR[method]

    # ---- model --------------------------------------------------------------------------------
    device = torch.device(config.device)
    model = build(method, cfg).to(device)
    model.train()
    optim = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=config.weight_decay)
    print(f"{PROG}: {label(method, size_name(config))} on {suite.name}: {len(tasks)} tasks, {len(ep.obs)} demo "
          f"states in {len(ep.start)} episodes ({data_info['dataset_id']}); {param_count(model):,} parameters "
          f"({4 * param_count(model):,} bytes float32); R_0 scale {norm.rtg_scale:g}", flush=True)
    if method == "prompt-dt-hn":
        obs_t = torch.from_numpy(norm.obs(ep.obs)).to(device)
        label_t = torch.from_numpy(ep.label).to(device)
        print(f"{PROG}: generated policy {cfg.spec.describe()}: {cfg.spec.param_count} parameters", flush=True)

    # ---- loop ---------------------------------------------------------------------------------
    tasks_per_step = min(config.tasks_per_step, len(tasks))
    history: list[dict] = []
    since: list[float] = []  # losses since the last record: each record is their mean
    started = time.time()
    bar = tqdm(range(config.steps), desc=PROG, disable=not config.progress, mininterval=2.0, file=sys.stderr)
    for step in bar:
        for group in optim.param_groups:
            group["lr"] = lr_at(step, config.steps, lr, warmup=config.warmup)
        chosen = rng.choice(len(tasks), size=tasks_per_step, replace=False)
        rows = np.stack([rng.choice(rows_of_task[k], size=batch) for k in chosen])  # (T, B) end steps / states
        if method == "prompt-dt-hn":
            prompt = sample_prompts(ep, chosen, cfg.prompt_steps, cfg.prompt_episodes, config.prompt_mode,
                                    rng).tensors(norm).to(device)  # one per task
            theta = model(prompt)  # (T, P)
            index = torch.from_numpy(rows).to(device)
            mean = batched_forward(cfg.spec, theta, obs_t[index])  # (T, B, act_dim)
            loss = (mean - label_t[index]).pow(2).mean()
        else:
            flat = rows.reshape(-1)  # (T*B,)
            w = {k: v.to(device) for k, v in windows(ep, flat, cfg.context, norm).items()}
            prompt = None
            if cfg.prompt_len:
                prompt = sample_prompts(ep, np.repeat(chosen, batch), cfg.prompt_steps, cfg.prompt_episodes,
                                        config.prompt_mode, rng).tensors(norm).to(device)
            pred = model(w["rtg"], w["obs"], w["act"], w["timesteps"], w["mask"], prompt)  # (T*B, K, act_dim)
            valid = w["mask"].unsqueeze(-1).to(pred.dtype)  # (T*B, K, 1)
            loss = ((pred - w["label"]).pow(2) * valid).sum() / (valid.sum() * cfg.act_dim)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optim.step()
        since.append(loss.item())
        if step % config.log_every == 0 or step == config.steps - 1:
            history.append({"step": step, "loss/mse": round(float(np.mean(since)), 6)})
            bar.set_postfix({"loss/mse": f"{history[-1]['loss/mse']:.4f}"})
            since = []
    bar.close()
    train_seconds = time.time() - started
    model.cpu().eval()  # saved, and evaluated, on the CPU

    # ---- save ---------------------------------------------------------------------------------
    prompts = None
    if cfg.prompt_len:
        prompts = prompt_bank(ep, cfg.prompt_steps, cfg.prompt_episodes, config.prompt_mode, config.prompt_bank,
                              config.seed)
    metrics = {"train_seconds": round(train_seconds, 1), "seconds_per_step": round(train_seconds / config.steps, 4),
               "final_mse": history[-1]["loss/mse"], "history": history, **data_info,
               "episodes_per_task": {t: int(len(ep.episodes_of(k))) for k, t in enumerate(tasks)}}
    train_args = {**asdict(config), "batch_per_task": batch, "lr": lr}
    save_baseline(out, model, method=method, size=size_name(config), suite=suite.name, tasks=tasks, norm=norm,
                  target_return=targets, prompts=prompts, prompt_mode=config.prompt_mode, command=command,
                  metrics=metrics, extra={"train_args": train_args})
    print(f"{PROG}: trained {config.steps} steps in {train_seconds:.0f} s ({train_seconds / config.steps:.3f} s/step), "
          f"MSE {history[0]['loss/mse']:.4f} at step 0, {history[-1]['loss/mse']:.4f} at the end (mean since the "
          f"previous record); wrote {out}", flush=True)
    return out

