"""Throughput of the batched mujoco-warp environment versus the number of worlds.

Two numbers per world count:
* ``physics_steps_per_s`` — world physics steps per second of the captured physics graph alone
  (3 substeps of 0.03 s + the kinematics the observations read), i.e. ``worlds × substeps × graph launches / s``;
* ``control_steps_per_s`` — world control steps (0.09 s actions) per second of the full environment ``step``
  (actions → goals, physics graph, observation, reward, success, auto-reset) with a 256-256-128 MLP policy in the
  loop, i.e. what PPO rollouts see.

``python benchmarks/env_throughput.py --device cpu --worlds 1 16 64 256`` (GPU: ``--device cuda --worlds 1024 4096
8192 16384 32768``). ``--actuators servo hydraulic`` measures both actuator kinds at every world count in the same
process (rows carry ``actuators``; the result's ``hydraulic_to_servo`` gives the control-step ratio per world count);
``--hydraulic-launches fused per-launch`` also measures the hydraulic env with a kernel launch per circuit step and
stage (the reference path of :class:`fidelity.lowfi.hydraulics.crane.HydraulicDriveConfig`). ``--profile`` (CUDA)
adds the GPU time per kernel per control step of every measured env, stepped without graphs, to the result.
Writes ``--json`` (default ``out/env_throughput_<device>.json``) and prints a Markdown table.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import torch

from fidelity.lowfi.env import make_env
from fidelity.lowfi.hydraulics.crane import HydraulicDriveConfig
from fidelity.lowfi.mjwarp import MjWarpSim
from fidelity.task import OBS_DIM, TaskConfig
from infra import cli
from infra.files import atomic_write_json
from infra.host import machine_info, made_by

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)
TASK = TaskConfig()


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


#: ``--hydraulic-launches`` choices → HydraulicDriveConfig.fused
LAUNCHES = {"fused": True, "per-launch": False}


def _hydraulic(actuators: str, launches: str) -> HydraulicDriveConfig | None:
    return HydraulicDriveConfig(fused=LAUNCHES[launches]) if actuators == "hydraulic" else None


def measure(num_worlds: int, device: str, seconds: float, actuators: str = "servo",
            launches: str = "per-launch") -> dict:
    env = make_env(num_worlds, device=device, seed=0, actuators=actuators,
                   hydraulic=_hydraulic(actuators, launches))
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
    row = {"actuators": actuators, **({"hydraulic_launches": launches} if actuators == "hydraulic" else {}),
           "num_worlds": num_worlds, "physics_steps_per_s": physics, "control_steps_per_s": control,
           "physics_graph_ms": 1e3 * t_phys / n if n else None, "nan_resets": env.nan_resets}
    if dev.type == "cuda":
        row["gpu_mem_allocated_gib"] = torch.cuda.max_memory_allocated(dev) / 2**30
    del env, sim
    return row


def profile(num_worlds: int, device: str, actuators: str, launches: str, control_steps: int = 10) -> dict:
    """GPU time per kernel (ms per control step, summed over its launches) of ``control_steps`` control steps of
    the physics without graphs (the same kernels the captured graph holds, launched one by one)."""
    import warp as wp

    sim = MjWarpSim(num_worlds, device, use_graphs=False, actuators=actuators,
                    hydraulic=_hydraulic(actuators, launches))
    for _ in range(2):
        sim.step()
    wp.synchronize()
    with wp.ScopedTimer("profile", print=False, synchronize=True, cuda_filter=wp.TIMING_KERNEL) as timer:
        for _ in range(control_steps):
            sim.step()
    per_kernel, launches_per_step = defaultdict(float), defaultdict(int)
    for r in timer.timing_results:
        per_kernel[r.name] += r.elapsed / control_steps
        launches_per_step[r.name] += 1
    total = sum(per_kernel.values())
    kernels = sorted(per_kernel, key=per_kernel.get, reverse=True)
    del sim
    return {"actuators": actuators, **({"hydraulic_launches": launches} if actuators == "hydraulic" else {}),
            "num_worlds": num_worlds, "control_steps": control_steps,
            "kernel_ms_per_control_step": total, "wall_ms_per_control_step": 1e3 * timer.elapsed / control_steps,
            "kernels": [{"name": k, "ms_per_control_step": per_kernel[k],
                         "launches_per_control_step": launches_per_step[k] / control_steps,
                         "share": per_kernel[k] / total if total else None} for k in kernels]}


def ratios(rows: list[dict]) -> list[dict]:
    """Hydraulic over servo control-step rate per world count (and hydraulic launch mode)."""
    servo = {r["num_worlds"]: r["control_steps_per_s"] for r in rows if r["actuators"] == "servo"}
    return [{"num_worlds": r["num_worlds"], "hydraulic_launches": r["hydraulic_launches"],
             "ratio": r["control_steps_per_s"] / servo[r["num_worlds"]]}
            for r in rows if r["actuators"] == "hydraulic" and r["num_worlds"] in servo]


def main(argv: list[str] | None = None) -> None:
    parser = cli.ArgumentParser(prog="python benchmarks/env_throughput.py", description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"], help="mujoco-warp device")
    parser.add_argument("--worlds", type=cli.positive_int, nargs="+", default=None,
                        help="world counts to measure; none: 1 16 64 256 on cpu, 1024 4096 8192 16384 32768 on cuda")
    parser.add_argument("--seconds", type=cli.positive_float, default=3.0, help="measuring time per row and mode")
    parser.add_argument("--actuators", nargs="+", choices=["servo", "hydraulic"], default=["servo"],
                        help="actuator kinds to measure at every world count, in this order")
    parser.add_argument("--hydraulic-launches", nargs="+", choices=list(LAUNCHES), default=["per-launch"],
                        help="hydraulic env kernel layouts to measure (fused: a launch per MuJoCo step; per-launch: "
                             "the default HydraulicDriveConfig, a launch per circuit step and stage)")
    parser.add_argument("--profile", action="store_true",
                        help="also record the GPU time per kernel per control step of every measured env (cuda)")
    parser.add_argument("--json", type=Path, default=None, help="result file; none: out/env_throughput_<device>.json")
    args = parser.parse_args(argv)
    if args.profile and args.device != "cuda":
        parser.error("--profile times kernels on the GPU: it needs --device cuda")
    out = args.json or ROOT / "out" / f"env_throughput_{args.device}.json"
    with cli.refusing():
        cli.refuse_missing_cuda(args.device)
        cli.refuse_unwritable_file(out, "--json")
    worlds = args.worlds or ([1, 16, 64, 256] if args.device == "cpu" else [1024, 4096, 8192, 16384, 32768])
    kinds = [(a, m) for a in args.actuators for m in (args.hydraulic_launches if a == "hydraulic" else [""])]
    rows, profiles = [], []
    for n in worlds:
        for actuators, launches in kinds:
            row = measure(n, args.device, args.seconds, actuators, launches)
            rows.append(row)
            label = actuators + (f" ({launches})" if actuators == "hydraulic" else "")
            print(f"{n:6d} worlds {label:22s}: {row['physics_steps_per_s']:12,.0f} physics steps/s  "
                  f"{row['control_steps_per_s']:12,.0f} control steps/s", flush=True)
            if args.profile:
                profiles.append(profile(n, args.device, actuators, launches))
                top = profiles[-1]["kernels"][:3]
                print("    " + ", ".join(f"{k['name']} {k['ms_per_control_step']:.3f} ms" for k in top), flush=True)
    result = {"benchmark": "env_throughput", **made_by(), "device": machine_info(args.device),
              "physics_dt_s": TASK.physics_dt_s,
              "substeps_per_control": TASK.physics_steps_per_control, "policy": "MLP 256-256-128 (ELU)", "rows": rows,
              **({"hydraulic_to_servo": ratios(rows)} if "hydraulic" in args.actuators else {}),
              **({"profiles": profiles} if args.profile else {})}
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, result)
    dev_name = result["device"]["gpu"] or result["device"]["cpu"]
    print(f"\n| worlds | actuators | physics steps/s | control steps/s (MLP in loop) |  ({dev_name})\n"
          "|---:|---|---:|---:|")
    for r in rows:
        label = r["actuators"] + (f" ({r['hydraulic_launches']})" if "hydraulic_launches" in r else "")
        print(f"| {r['num_worlds']} | {label} | {r['physics_steps_per_s']:,.0f} | {r['control_steps_per_s']:,.0f} |")
    for r in result.get("hydraulic_to_servo", []):
        print(f"hydraulic ({r['hydraulic_launches']}) / servo at {r['num_worlds']} worlds: {r['ratio']:.3f}")
    print(f"wrote {out}")


if __name__ == "__main__":
    cli.run_main(main)
