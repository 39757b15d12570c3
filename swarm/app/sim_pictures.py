"""``swarm sim``'s pictures and tracks: mission.png, uncertainty.png, tracks.geojson."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["mission_picture", "uncertainty_picture", "write_tracks"]


def mission_picture(
    db_path: Path,
    ground: dict[str, Any],
    out: Path,
    first: int,
    steps: int,
    agent_reports: dict[str, dict[str, Any]] | None = None,
) -> None:
    """``mission.png``: the final estimated depth, each UAV's flown track and its drops."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarm.pce.database import read_database

    db = read_database(db_path)
    xi = np.asarray(ground.get("xi") or np.zeros(len(db.priors)))
    t_last = min(first + steps - 1, db.times_s.size - 1)
    depth = np.maximum(db.pce("depth").evaluate(xi)[t_last], 0.0) if "depth" in db.coef else None
    hx, hy = db.grid.spacing
    ny, nx = db.grid.shape
    fig, ax = plt.subplots(figsize=(7, 5.4))
    if depth is not None:
        im = ax.imshow(depth, cmap="Blues", extent=(0, nx * hx, ny * hy, 0))
        fig.colorbar(im, ax=ax, label="estimated depth at the last step, m")
    by_agent: dict[str, list[tuple[int, list[int]]]] = {}
    for d in ground.get("drop_cells", []):
        by_agent.setdefault(d["agent"], []).append((d["step"], d["cell"]))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (agent, drops) in enumerate(sorted(by_agent.items())):
        col = colors[i % len(colors)]
        track = (agent_reports or {}).get(agent, {}).get("track") or []
        if len(track) > 1:
            tr = np.array(track, dtype=float)
            ax.plot(tr[:, 1], tr[:, 2], "-", color=col, lw=0.9, alpha=0.8)
        pts = np.array([c for _, c in sorted(drops)], dtype=float)
        xy = db.grid.centres_m(pts)
        ax.plot(xy[:, 0], xy[:, 1], "o", color=col, ms=4, label=f"{agent}: track and drops")
    ax.set_xlim(0, nx * hx)
    ax.set_ylim(ny * hy, 0)
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m (south)")
    ax.set_title("swarm sim: flown tracks and drifter drops on the final estimate")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "mission.png", dpi=110)
    plt.close(fig)


def write_tracks(agent_reports: dict[str, dict[str, Any]], out: Path, db_path: Path) -> None:
    """``tracks.geojson``: each UAV's track in WGS84 lon/lat, times in mission s."""
    from swarm.pce.database import read_database

    grid = read_database(db_path).grid
    feats = []
    for a, r in sorted(agent_reports.items()):
        tr = r.get("track") or []
        if len(tr) < 2:
            continue
        lon, lat = grid.to_lonlat([p[1] for p in tr], [p[2] for p in tr])
        feats.append({
            "type": "Feature",
            "properties": {"agent": a, "times_s": [p[0] for p in tr]},
            "geometry": {"type": "LineString",
                         "coordinates": [[round(float(x), 7), round(float(y), 7)]
                                         for x, y in zip(lon, lat, strict=True)]},
        })  # fmt: skip
    (out / "tracks.geojson").write_text(json.dumps({
        "type": "FeatureCollection", "name": "UAV tracks (WGS84 lon/lat)", "features": feats,
    }) + "\n")  # fmt: skip


def uncertainty_picture(report: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.arange(1, report["steps"] + 1)
    truth = np.asarray(report["param_truth"])
    names = report["param_names"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    ax = axes[0]
    for i, name in enumerate(names):
        rows = [(s, h) for s, h in zip(steps, report["per_step"], strict=True) if h]
        if not rows:
            continue
        xs = [s for s, _ in rows]
        mid = [h["xi"][i] for _, h in rows]
        (line,) = ax.plot(xs, mid, "-o", ms=3, label=name)
        if rows[0][1].get("credible_lower") is not None:
            lo = [h["credible_lower"][i] for _, h in rows]
            hi = [h["credible_upper"][i] for _, h in rows]
        else:
            lo = [h["lower"][i] for _, h in rows]
            hi = [h["upper"][i] for _, h in rows]
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.15)
        ax.axhline(truth[i], color=line.get_color(), ls=":", lw=1)
    ax.set_xlabel("planning step")
    ax.set_ylabel("parameter, prior SD (band: 90 % interval; dotted: truth)")
    ax.legend(fontsize=8)
    ax = axes[1]
    for i, name in enumerate(names):
        rows = [(s, h) for s, h in zip(steps, report["per_step"], strict=True)
                if h and h.get("sd") is not None]  # fmt: skip
        if rows:
            ax.semilogy([s for s, _ in rows], [h["sd"][i] for _, h in rows], "-o", ms=3,
                        label=name)  # fmt: skip
    rmse = [np.nan if v is None else v for v in report["rmse_per_step"]]
    ax.semilogy(steps, rmse, "k--", lw=1.5, label="RMSE against the truth")
    base = report.get("baseline") or {}
    for m in ("planned", base.get("policy")):
        if m and m in base:
            vals = [np.nan if v is None else v for v in base[m]["rmse_per_step"]]
            ax.semilogy(np.arange(1, len(vals) + 1), vals, ":", label=f"offline {m} RMSE")
    ax.set_xlabel("planning step")
    ax.set_ylabel("posterior SD, RMSE (prior SD)")
    ax.legend(fontsize=7)
    ax = axes[2]
    crit = [c if c is not None else np.nan for c in report["criterion_per_step"]]
    ax.semilogy(steps, crit, "-o", ms=3, label="mission")
    ax.set_xlabel("planning step")
    ax.set_ylabel("the PCE paper's eq. 9 (not the uncertainty)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "uncertainty.png", dpi=110)
    plt.close(fig)
