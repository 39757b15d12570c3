"""Tables and pictures of the world sensing experiment (:mod:`swarm.app.sensing_world`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["world_figures", "world_markdown"]


def _f(x: Any, fmt: str = ".4g") -> str:
    return "n/a" if x is None or not np.isfinite(x) else format(x, fmt)


def world_markdown(res: dict[str, Any]) -> str:
    """Final-step medians, ratios with their bootstrap intervals, per-step RMSE and SDs."""
    names = res["param_names"]
    me = res["calibration"]["model_error"]
    lines = [
        f"# sensing experiment: {res['scenario']}, truth={res['truth']}, "
        f"measure={res['measure']}, {res['agents']} UAVs x {res['horizon']}-step horizon, "
        f"{res['steps']} steps from flood time {res['sensing_start_s']:g} s, "
        f"{res['seeds']} seeds (medians)",
        "",
        f"model error (calibrated on {len(res['calibration']['seeds'])} other worlds): "
        f"velocity {me['velocity_floor_m_s']:.3g} m/s + {100 * me['velocity_rel']:.3g} %, "
        f"depth {me['depth_floor_m']:.3g} m + {100 * me['depth_rel']:.3g} %, "
        f"correlation: {100 * me.get('corr_map', 0.0):.0f} % map-wide, "
        f"{100 * me.get('corr_local', 1.0):.0f} % over {me['corr_length_m']:.0f} m; "
        f"{me['corr_time_s']:.0f} s in time",
        "",
        "| method | param RMSE (prior SD) | trace cov | 90 % CI coverage | set-membership width "
        "| paper's eq. 9 | stranded | below draft | no drop |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m, v in res["final"].items():
        mm = res["methods"][m]
        lines.append(
            f"| {m} | {_f(v['param_rmse'])} | {_f(v['a_opt'])} | {_f(v['ci90_coverage'], '.0%')} "
            f"| {_f(v['interval_width'])} | {_f(v['criterion'])} | {mm['stranded']} "
            f"| {mm['below_draft']} | {mm['skipped']} |"
        )
    lines += [
        "",
        "| ratio of median final RMSE | value | 90 % bootstrap interval |",
        "|---|---|---|",
    ]
    for key, r in res["ratios"].items():
        lines.append(f"| {key} | {r['ratio']:.3f} | {r['ci90'][0]:.3f} - {r['ci90'][1]:.3f} |")
    methods = list(res["methods"])
    lines += ["", "param RMSE per step:", "", "| step | " + " | ".join(methods) + " |"]
    lines.append("|---|" + "---|" * len(methods))
    for s in range(res["steps"]):
        vals = " | ".join(_f(res["methods"][m]["param_rmse"][s]) for m in methods)
        lines.append(f"| {s + 1} | {vals} |")
    if "planned" in res["methods"]:
        sd = np.array(res["methods"]["planned"]["posterior_sd"])
        lines += ["", "planned: posterior SD per step (prior SDs):", ""]
        lines.append("| step | " + " | ".join(names) + " |")
        lines.append("|---|" + "---|" * len(names))
        for s in range(res["steps"]):
            lines.append(f"| {s + 1} | " + " | ".join(_f(v, ".3f") for v in sd[s]) + " |")
    return "\n".join(lines) + "\n"


def world_figures(res: dict[str, Any], out: Path) -> list[str]:
    """trajectories.png (seed 0's drops on the mean depth) and uncertainty.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pb = res["_pb"]
    rec = res["records"][0]
    methods = list(res["methods"])
    fig, axes = plt.subplots(1, len(methods), figsize=(3.6 * len(methods), 3.4), squeeze=False)
    w, h = pb.grid.extent_m
    depth = pb.prior.fit.values[pb.first + pb.steps - 1, :, :, 2]
    for ax, m in zip(axes[0], methods, strict=True):
        ax.imshow(depth, cmap="Blues", extent=(0, w, h, 0))
        track = rec["methods"][m]["track"]
        for u in range(pb.agents):
            cells = [pb.starts[u].tolist()] + [row[u] for row in track if row[u] is not None]
            xy = pb.grid.centres_m(np.array(cells))
            ax.plot(xy[:, 0], xy[:, 1], "-o", ms=3, lw=1.2)
        ax.set_title(m, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("drops of seed 0 on the prior mean depth at the last step", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "trajectories.png", dpi=110)
    plt.close(fig)
    names = res["param_names"]
    fig, axes = plt.subplots(1, 1 + len(names), figsize=(3.3 * (1 + len(names)), 3.2))
    steps = np.arange(1, res["steps"] + 1)
    for m in methods:
        axes[0].plot(steps, res["methods"][m]["param_rmse"], "-o", ms=3, label=m)
        sd = np.array(res["methods"][m]["posterior_sd"])
        for q in range(len(names)):
            axes[1 + q].plot(steps, sd[:, q], "-o", ms=3, label=m)
    axes[0].set_title("parameter RMSE against the truth (prior SD)", fontsize=8)
    for q, n in enumerate(names):
        axes[1 + q].set_title(f"posterior SD of {n} (prior SD)", fontsize=8)
    for ax in axes:
        ax.set_yscale("log")
        ax.set_xlabel("step")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "uncertainty.png", dpi=110)
    plt.close(fig)
    return ["trajectories.png", "uncertainty.png"]
