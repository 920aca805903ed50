"""Record real Meta-World observations (scripted expert driving the env) for the firmware examples.

The firmware replays these observations through the policy and compares the actions with the
host build bit for bit. The recording is committed (data/*.json) so run_all.sh needs no MuJoCo;
re-record with (in the project's environment: it needs metaworld):

    python firmware_examples/tools/record_observations.py --env reach-v3 --steps 24 \
        -o firmware_examples/data/reach-v3.json

Observations are stored as float32 bit patterns (exact) and as %.9g decimals (for readers).
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import tempfile


def f32_bits(value: float) -> int:
    """The IEEE-754 binary32 bit pattern of value rounded to float32."""
    return struct.unpack("<I", struct.pack("<f", value))[0]


def record(env_name: str, steps: int, seed: int) -> dict:
    """Roll out the scripted expert for `steps` steps and return the observations seen."""
    import metaworld
    import metaworld.policies
    import numpy as np

    benchmark = metaworld.MT1(env_name, seed=seed)
    env = benchmark.train_classes[env_name]()
    env.set_task(benchmark.train_tasks[0])
    expert = metaworld.policies.ENV_POLICY_MAP[env_name]()
    obs, _ = env.reset(seed=seed)
    rows: list[list[float]] = []
    for _ in range(steps):
        obs32 = np.asarray(obs, dtype=np.float32)
        rows.append([float(v) for v in obs32])
        action = np.clip(expert.get_action(obs), -1.0, 1.0)
        obs, _, _, _, _ = env.step(action)
    env.close()
    return {
        "source": f"metaworld.MT1({env_name!r}, seed={seed}), train_tasks[0], "
                  f"ENV_POLICY_MAP[{env_name!r}] expert (actions clipped to [-1, 1]), reset(seed={seed})",
        "command": " ".join(["python", "firmware_examples/tools/record_observations.py"] + sys.argv[1:]),
        "env": env_name,
        "steps": steps,
        "obs_dim": len(rows[0]),
        "obs_bits": [[f"0x{f32_bits(v):08x}" for v in row] for row in rows],
        "obs": [[float(f"{v:.9g}") for v in row] for row in rows],
    }


def dumps_compact(data: dict) -> str:
    """JSON with one observation per line, so a diff of a re-recording stays readable."""
    lines = ["{"]
    items = list(data.items())
    for n, (key, value) in enumerate(items):
        comma = "," if n + 1 < len(items) else ""
        if isinstance(value, list):
            rows = ",\n".join("  " + json.dumps(row) for row in value)
            lines.append(f" {json.dumps(key)}: [\n{rows}\n ]{comma}")
        else:
            lines.append(f" {json.dumps(key)}: {json.dumps(value)}{comma}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="reach-v3", help="Meta-World v3 environment name")
    parser.add_argument("--steps", type=int, default=24, help="number of observations to record")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-o", "--output", required=True)
    args = parser.parse_args(argv)
    data = record(args.env, args.steps, args.seed)
    directory = os.path.dirname(os.path.abspath(args.output))
    with tempfile.NamedTemporaryFile("w", dir=directory, delete=False, suffix=".tmp") as handle:
        handle.write(dumps_compact(data))
    os.chmod(handle.name, 0o644)
    os.replace(handle.name, args.output)
    print(f"wrote {args.steps} observations of {args.env} to {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
