"""Throughput of the batched mujoco-warp environment versus the number of worlds.

Two numbers per world count:
* ``physics_steps_per_s`` — world physics steps per second of the captured physics graph alone
  (3 substeps of 0.03 s + the kinematics the observations read), i.e. ``worlds × substeps × graph launches / s``;
* ``control_steps_per_s`` — world control steps (0.09 s actions) per second of the full environment ``step``
  (actions → goals, physics graph, observation, reward, success, auto-reset) with a 256-256-128 MLP policy in the
  loop, i.e. what PPO rollouts see.

``python benchmarks/env_throughput.py --device cpu --worlds 1 16 64 256`` (GPU: ``--device cuda --worlds 1024 4096
8192 16384 32768``). Writes ``--json`` (default ``out/env_throughput_<device>.json``) and prints a Markdown table.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch

from fidelity.lowfi.env import make_env
from fidelity.task import OBS_DIM
from infra import cli
from infra.files import atomic_write_json
from infra.host import machine_info, made_by

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        import warp as wp

        wp.synchronize()
        torch.cuda.synchronize(device)


def mlp(device: torch.device) -> torch.nn.Module:
    return torch.nn.Sequential(
        torch.nn.Linear(OBS_DIM, 256), torch.nn.ELU(), torch.nn.Linear(256, 256), torch.nn.ELU(),
        torch.nn.Linear(256, 128), torch.nn.ELU(), torch.nn.Linear(128, 6),
    ).to(device)


def measure(num_worlds: int, device: str, seconds: float) -> dict:
    env = make_env(num_worlds, device=device, seed=0)
    sim, dev = env.sim, env.device
    policy = mlp(dev)
    # physics graph alone
    for _ in range(3):
        sim.step()
    _sync(dev)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds or n < 5:
        for _ in range(10):
            sim.step()
        n += 10
        _sync(dev)
    t_phys = time.perf_counter() - t0
    physics = num_worlds * sim.physics_steps_per_control * n / t_phys
    # full env step with the MLP in the loop
    obs = env.get_observations()["policy"]
    with torch.inference_mode():
        for _ in range(3):
            obs = env.step(torch.tanh(policy(obs)))[0]["policy"]
        _sync(dev)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or n < 5:
            for _ in range(10):
                obs = env.step(torch.tanh(policy(obs)))[0]["policy"]
            n += 10
            _sync(dev)
        t_ctrl = time.perf_counter() - t0
    control = num_worlds * n / t_ctrl
    row = {"num_worlds": num_worlds, "physics_steps_per_s": physics, "control_steps_per_s": control,
           "physics_graph_ms": 1e3 * t_phys / n if n else None, "nan_resets": env.nan_resets}
    if dev.type == "cuda":
        row["gpu_mem_allocated_gib"] = torch.cuda.max_memory_allocated(dev) / 2**30
    del env, sim
    return row


def main(argv: list[str] | None = None) -> None:
    parser = cli.ArgumentParser(prog="python benchmarks/env_throughput.py", description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"], help="mujoco-warp device")
    parser.add_argument("--worlds", type=cli.positive_int, nargs="+", default=None,
                        help="world counts to measure; none: 1 16 64 256 on cpu, 1024 4096 8192 16384 32768 on cuda")
    parser.add_argument("--seconds", type=cli.positive_float, default=3.0, help="measuring time per row and mode")
    parser.add_argument("--json", type=Path, default=None, help="result file; none: out/env_throughput_<device>.json")
    args = parser.parse_args(argv)
    out = args.json or ROOT / "out" / f"env_throughput_{args.device}.json"
    with cli.refusing():
        cli.refuse_missing_cuda(args.device)
        cli.refuse_unwritable_file(out, "--json")
    worlds = args.worlds or ([1, 16, 64, 256] if args.device == "cpu" else [1024, 4096, 8192, 16384, 32768])
    rows = []
    for n in worlds:
        row = measure(n, args.device, args.seconds)
        rows.append(row)
        print(f"{n:6d} worlds: {row['physics_steps_per_s']:12,.0f} physics steps/s  "
              f"{row['control_steps_per_s']:12,.0f} control steps/s", flush=True)
    result = {"benchmark": "env_throughput", **made_by(), "device": machine_info(args.device),
              "physics_dt_s": 0.03, "substeps_per_control": 3, "policy": "MLP 256-256-128 (ELU)", "rows": rows}
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, result)
    dev_name = result["device"]["gpu"] or result["device"]["cpu"]
    print(f"\n| worlds | physics steps/s | control steps/s (MLP in loop) |  ({dev_name})\n|---:|---:|---:|")
    for r in rows:
        print(f"| {r['num_worlds']} | {r['physics_steps_per_s']:,.0f} | {r['control_steps_per_s']:,.0f} |")
    print(f"wrote {out}")


if __name__ == "__main__":
    cli.run_main(main)
