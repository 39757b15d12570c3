"""``swarm sim``'s report: what the mission did, from what the ground, the world and the agents recorded."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from swarm.world.model import hidden_parameters

__all__ = [
    "SILENT_S",
    "agreement_line",
    "build_report",
    "failed_steps",
    "markdown",
    "measurement_accounting",
    "plan_agreement",
    "plan_quality",
    "planning_failures",
    "quality_line",
    "teams_per_step",
    "trajectory_line",
    "trajectory_summary",
]

#: an agent whose state the monitor has not heard for this long (wall s) went silent
SILENT_S = 3.0


def _coverage_pct(
    world_dir: Path, agent_reports: dict[str, dict[str, Any]], threshold_m: float
) -> float | None:
    """% of the truly flooded cells (final step) under any UAV's track (1-cell footprint)."""
    from swarm.routing.coverage import coverage_of

    try:
        z = np.load(world_dir / "truth.npz")
    except OSError:
        return None
    depth = z["depth"]
    hx, hy = float(z["dx"]), float(z["dy"])
    flooded = depth[-1] > threshold_m
    if not flooded.any():
        return None
    seen = np.zeros_like(flooded)
    for rep in agent_reports.values():
        tr = np.asarray(rep.get("track") or [], dtype=np.float64).reshape(-1, 3)
        if len(tr) < 2:
            continue
        pts = np.stack([tr[:, 2] / hy - 0.5, tr[:, 1] / hx - 0.5], axis=1)
        mask, _ = coverage_of(pts, flooded, 1)
        seen |= mask
    return float(100.0 * np.count_nonzero(seen & flooded) / np.count_nonzero(flooded))


def plan_agreement(agent_reports: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """How far every agent's plan of each step agrees, solo fallbacks included.

    Every plan an agent made for a step is compared, solo fallbacks included.
    ``disagreements``: distinct plans beyond the first among those of one
    (step, team). ``same_inputs``: those among plans made from identical inputs
    (the estimate used, the team's start cells): a defect, the planner is not
    deterministic; the rest come from late data (a peer's drop or an estimate
    that reached one agent after it planned), which a slow machine or link
    produces and the report says. ``team_splits``: the steps whose plans were
    made by different teams (a solo plan because the joint one failed, a peer
    heard late or not at all), with the teams; the agents did not agree there.
    """
    by_step: dict[int, list[dict[str, Any]]] = {}
    for rep in agent_reports.values():
        for p in rep.get("plans", []):
            by_step.setdefault(int(p["step"]), []).append(p)
    total = same = 0
    splits: list[dict[str, Any]] = []
    for step in sorted(by_step):
        plans = by_step[step]
        teams = sorted({tuple(p["team"]) for p in plans})
        if len(teams) > 1:  # a solo fallback or a peer heard late: said, with the teams
            splits.append({"step": step, "teams": [list(t) for t in teams]})
        for team in teams:
            mine = [p for p in plans if tuple(p["team"]) == team]
            total += len({json.dumps(p["cells"]) for p in mine}) - 1
            for inputs in {json.dumps(p.get("inputs") or {}, sort_keys=True) for p in mine}:
                same += len({json.dumps(p["cells"]) for p in mine
                             if json.dumps(p.get("inputs") or {}, sort_keys=True) == inputs}) - 1  # fmt: skip
    return {"disagreements": total, "same_inputs": same, "team_splits": splits}


def teams_per_step(agent_reports: dict[str, dict[str, Any]]) -> dict[str, list[list[str]]]:
    """step -> the teams whose plans the agents flew that step (one team when all agreed)."""
    out: dict[int, set[tuple[str, ...]]] = {}
    for rep in agent_reports.values():
        for p in rep.get("plans", []):
            out.setdefault(int(p["step"]), set()).add(tuple(p["team"]))
    return {str(s): [list(t) for t in sorted(v)] for s, v in sorted(out.items())}


def planning_failures(agent_reports: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every joint plan that failed: agent, step, reason (the agent flew a solo plan instead)."""
    out: list[dict[str, Any]] = []
    for a, r in sorted(agent_reports.items()):
        listed = r.get("plan_failures") or r.get("planning_failures")
        if listed:
            out += [{"agent": a, "step": f.get("step"), "reason": f.get("reason", "")}
                    for f in listed]  # fmt: skip
        elif r.get("planning_errors"):
            out.append({"agent": a, "step": None,
                        "reason": f"{r['planning_errors']} joint plans failed (see its log)"})  # fmt: skip
    return out


def failed_steps(agent_reports: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every step an agent flew without dropping (the release failed): agent, step, why."""
    out = []
    for a, r in sorted(agent_reports.items()):
        for x in r.get("steps") or []:
            if x.get("outcome") == "failed":
                out.append({"agent": a, "step": x.get("step"), "reason": x.get("reason"),
                            "detail": x.get("detail", "")})  # fmt: skip
    return out


def plan_quality(agent_reports: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """How good the flown plans were: one certificate per (step, team), from whoever made it.

    ``proven``: plans proven optimal (the exact planner); ``certified``: plans
    with a lower bound from the convex relaxation (cvxpy's SDP or Frank-Wolfe),
    with the median and largest gap; ``uncertified``: the rest, with why.
    """
    best: dict[tuple[int, tuple[str, ...]], dict[str, Any]] = {}
    for r in agent_reports.values():
        for c in r.get("certificates") or []:
            key = (int(c["step"]), tuple(c["team"]))
            have = best.get(key)
            if (
                have is None
                or (have.get("gap") is None and c.get("gap") is not None)
                or (
                    str(have.get("error", "")).startswith("certified by")
                    and not str(c.get("error", "")).startswith("certified by")
                )
            ):
                best[key] = c
    certs = list(best.values())
    gaps = [float(c["gap"]) for c in certs if c.get("gap") is not None and not c["proven_optimal"]]
    return {
        "plans": len(certs),
        "proven": sum(1 for c in certs if c["proven_optimal"]),
        "certified": len(gaps),
        "gap_median": float(np.median(gaps)) if gaps else None,
        "gap_max": float(max(gaps)) if gaps else None,
        "bound_methods": sorted(
            {
                str(c["bound_method"])
                for c in certs
                if c.get("bound_method") and not c["proven_optimal"]
            }
        ),
        "uncertified": sorted(
            {
                c.get("error") or "no relaxation for this criterion"
                for c in certs
                if c.get("gap") is None
            }
        ),
    }


def trajectory_summary(agent_reports: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The vehicles' routes flown as smooth trajectories (OSQP) and as the fallback."""
    out: dict[str, Any] = {"smoothed_routes": 0, "fallback_routes": 0, "max_speed_m_s": 0.0,
                           "max_acc_m_s2": 0.0, "qp_solve_s": 0.0, "fallback_reasons": []}  # fmt: skip
    for r in agent_reports.values():
        t = (r.get("vehicle") or {}).get("trajectory") or {}
        for k in ("smoothed_routes", "fallback_routes", "qp_solve_s"):
            out[k] += t.get(k, 0)
        for k in ("max_speed_m_s", "max_acc_m_s2"):
            out[k] = max(out[k], float(t.get(k, 0.0)))
        out["fallback_reasons"] += list(t.get("fallback_reasons") or [])
    return out


def measurement_accounting(
    steps: int, ground: dict[str, Any], agent_reports: dict[str, dict[str, Any]],
    finished: set[str], first: int = 0,
) -> dict[str, Any]:  # fmt: skip
    """Which measurements were expected, stored, lost, or never made.

    A step an agent flew is one its report's ``steps`` records say it flew (or,
    from a report without them, for an agent that finished its mission
    (``finished``), one it did not report skipped), or one whose drop the
    ground stored (drops carry the database step, planning step + ``first``;
    measurement ids the planning step). The measurement of a step a finished
    agent flew is expected, and so is every measurement an agent reports sent. *Lost* means expected and never
    stored; an agent that died before measuring a drop it made is counted as
    *not measured*, apart from the lost.
    """
    got = list(ground.get("measurement_ids", []))
    dropped: dict[str, set[int]] = {}
    for d in ground.get("drop_cells", []):
        dropped.setdefault(str(d["agent"]), set()).add(int(d["step"]) - first)
    expected: set[str] = set()
    not_measured: set[str] = set()
    for a, r in agent_reports.items():
        records = r.get("steps")
        if records is not None:  # the agent's own record of every step, written as it went
            flown = {int(x["step"]) for x in records if x.get("outcome") == "flown"}
            sent = {str(x["measurement_id"]) for x in records if x.get("measurement_id")}
        else:  # only its last words: the steps it did not say it skipped
            skipped = set(r.get("skipped_steps") or [])
            flown = {s for s in range(steps) if s not in skipped} if a in finished else set()
            sent = set(r.get("measurements_sent") or [])
        flown |= dropped.get(a, set())
        ids = {f"{a}-m{s}" for s in flown}
        if a in finished:
            expected |= ids | sent
        else:  # the agent died: what it sent is owed, what it never made is not lost
            expected |= sent | (ids & set(got))
            not_measured |= ids - sent - set(got)
    missing = sorted(expected - set(got))
    return {
        "expected": sorted(expected),
        "stored": got,
        "missing": missing,
        "not_measured": sorted(not_measured),
        "exactly_once": sorted(got) == sorted(expected) and len(set(got)) == len(got),
    }


def estimates_per_step(
    history: list[dict[str, Any]], steps: int, skipped: dict[str, set[int]], truth: Any
) -> dict[str, Any]:
    """Per planning step, the first estimate that holds every measurement of steps 0..s (a
    skipped step measures nothing): its parameters, intervals and error against the truth."""
    per_step: list[dict[str, Any] | None] = []
    for s_i in range(steps):
        need = sum(sum(1 for q in range(s_i + 1) if q not in sk) for sk in skipped.values())
        per_step.append(next((e for e in history if e["n_measurements"] >= need), None))

    def rmse(h: dict[str, Any]) -> float:
        return float(np.sqrt(np.mean((np.asarray(h["xi"]) - truth) ** 2)))

    rows = [
        None if h is None else {
            "version": h["version"], "n_measurements": h["n_measurements"], "xi": h["xi"],
            "lower": h["lower"], "upper": h["upper"], "criterion": h["criterion"],
            "rmse": rmse(h), "sd": h.get("sd"), "credible_lower": h.get("credible_lower"),
            "credible_upper": h.get("credible_upper"),
        }
        for h in per_step
    ]  # fmt: skip
    return {
        "per_step": rows,
        # the PCE paper's eq. 9, reported as that: not the mission's uncertainty (docs/sensing.md)
        "criterion_per_step": [h["criterion"] if h else None for h in per_step],
        "rmse_per_step": [rmse(h) if h else None for h in per_step],
        "param_rmse_per_step": [rmse(h) if h else None for h in per_step],
        "posterior_sd_per_step": [h.get("sd") if h else None for h in per_step],
        "ci90_holds_truth": _ci90_holds(history[-1] if history else None, truth),
    }


def build_report(
    args: argparse.Namespace, scenario: Any, steps: int, first: int, ground: dict[str, Any],
    world: dict[str, Any], agent_reports: dict[str, dict[str, Any]],
    outages: list[dict[str, Any]], wall: float, out: Path,
    *, silences: list[dict[str, Any]] | None = None, finished: set[str] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The report of a mission from the records of the ground, the world and the agents."""
    from ground_station.service import GroundConfig

    # a step an agent skipped (it was behind the clock) made no measurement: not flown, not lost
    skipped = {a: set(r.get("skipped_steps") or []) for a, r in agent_reports.items()}
    done = set(agent_reports) if finished is None else finished
    acct = measurement_accounting(steps, ground, agent_reports, done, first)
    expected, got = acct["expected"], acct["stored"]
    agreement = plan_agreement(agent_reports)
    k = len(scenario.priors)
    truth = np.asarray(world.get("param_truth") or hidden_parameters(args.truth_seed, k))
    xi = np.asarray(ground.get("xi") or np.zeros_like(truth))
    history = ground.get("history", [])
    legs = {a: r.get("coverage", {}) for a, r in agent_reports.items()}
    return {
        "mission": args.mission,
        "scenario": scenario.name,
        "agents": len(agent_reports),
        "steps": steps,
        "first_step": first,
        "time_scale": args.time_scale,
        # the world halves the speed-up when an agent falls two steps behind the clock
        "clock_changes": world.get("clock_changes", []),
        "time_scale_final": world.get("time_scale", args.time_scale),
        "skipped_steps": {a: r.get("skipped_steps", []) for a, r in agent_reports.items()},
        "wall_s": wall,
        "param_names": world.get("param_names") or list(scenario.parameter_names),
        "param_truth": truth.tolist(),
        "param_estimate": xi.tolist(),
        "param_lower": ground.get("lower"),
        "param_upper": ground.get("upper"),
        **estimates_per_step(history, steps, skipped, truth),
        "param_rmse": float(np.sqrt(np.mean((xi - truth) ** 2))),
        "prior_rmse": float(np.sqrt(np.mean(truth**2))),
        "coverage_pct": _coverage_pct(
            out / "world", agent_reports, GroundConfig().flood_threshold_m
        ),
        "legs": legs,
        "uav": {
            a: {
                "distance_m": (r.get("vehicle") or {}).get("distance_m"),
                "battery": (r.get("vehicle") or {}).get("battery"),
                "flooded_cells_inspected": legs[a].get("flooded_cells"),
                "straight_flooded_cells": legs[a].get("straight_flooded_cells"),
                "late_drops": r.get("late_drops"),
                "planning_errors": r.get("planning_errors"),
                "link_log": r.get("link_log", []),
            }
            for a, r in agent_reports.items()
        },
        "lost_measurements": len(acct["missing"]),
        "missing": acct["missing"],
        "not_measured": acct["not_measured"],
        "measurements_expected": len(expected),
        "steps_not_flown": sum(len(v) for v in skipped.values()),
        "measurements_stored": len(got),
        "exactly_once": acct["exactly_once"],
        "plan_disagreements": agreement["disagreements"],
        "plan_disagreements_same_inputs": agreement["same_inputs"],
        "plan_team_splits": agreement["team_splits"],
        "teams_per_step": teams_per_step(agent_reports),
        "planning_failures": planning_failures(agent_reports),
        "failed_steps": failed_steps(agent_reports),
        "plan_quality": plan_quality(agent_reports),
        "trajectories": trajectory_summary(agent_reports),
        "late_drops": int(sum(int(r.get("late_drops") or 0) for r in agent_reports.values())),
        "drops_stored": len(ground.get("drop_cells", [])),
        "silences": list(silences or []),
        "relayed_messages": int(sum(r.get("relayed_sent", 0) for r in agent_reports.values())),
        "link_outages": outages,
        "estimate_version": ground.get("estimate_version"),
        "world": {k2: world.get(k2) for k2 in ("served", "drifters", "param_physical")},
        "ground": {k2: v for k2, v in ground.items() if k2 not in ("measurement_ids", "history")},
        "estimates": history,
        "agent_reports": {
            a: {k2: v for k2, v in r.items() if k2 not in ("plans", "track")}
            for a, r in agent_reports.items()
        },
        "artifacts": [
            str(out / n)
            for n in (
                "report.json",
                "report.md",
                "mission.png",
                "uncertainty.png",
                "tracks.geojson",
                "world/drifters.geojson",
                "ground/ground.sqlite",
            )
        ]
        + [str(out / "logs")],
    }


def _security_line(sec: dict[str, Any]) -> str:
    if not sec.get("secure"):
        return "NONE (--insecure: plain TCP, unsigned payloads)"
    dropped = sec.get("ground_dropped") or {}
    said = ", ".join(f"{n} {k}" for k, n in sorted(dropped.items())) or "none"
    return f"mutual TLS links, signed payloads; messages the ground dropped: {said}"


def agreement_line(r: dict[str, Any]) -> str:
    total, same = r["plan_disagreements"], r.get("plan_disagreements_same_inputs", 0)
    splits = r.get("plan_team_splits") or []
    failed = r.get("planning_failures") or []
    if not total and not splits and not failed:
        return "all agents agreed"
    late = total - same
    parts = (
        [f"{late} differed, planned from different data (late drops or estimates)"] if late else []
    )
    if same:
        parts.append(f"{same} differed from the same inputs (a defect)")
    if failed:
        parts.append(f"{len(failed)} failed (" + ", ".join(
            f"{f['agent']} step {f['step']}" for f in failed[:3]) + ")")  # fmt: skip
    if splits:
        parts.append(f"{len(splits)} steps planned by different teams (" + "; ".join(
            f"step {sp['step']}: " + " vs ".join("+".join(t) for t in sp["teams"])
            for sp in splits[:3]) + ")")  # fmt: skip
    return "; ".join(parts)


def quality_line(r: dict[str, Any]) -> str:
    q = r.get("plan_quality") or {}
    if not q.get("plans"):
        return "plans: none recorded"
    text = f"plans: {q['proven']} of {q['plans']} proven optimal"
    if q.get("certified"):
        text += (f", {q['certified']} certified within {q['gap_median']:.1%} of the optimum "
                 f"(median; largest {q['gap_max']:.1%}; {', '.join(q['bound_methods'])})")  # fmt: skip
    rest = q["plans"] - q["proven"] - q.get("certified", 0)
    if rest:
        text += f", {rest} not certified ({'; '.join(q['uncertified'])[:160]})"
    return text


def trajectory_line(r: dict[str, Any]) -> str:
    t = r.get("trajectories") or {}
    n, f = int(t.get("smoothed_routes", 0)), int(t.get("fallback_routes", 0))
    if not n and not f:
        return "vehicles: no smooth trajectories recorded"
    return (f"vehicles: {n} routes flown as smooth trajectories (OSQP; peaks "
            f"{t['max_speed_m_s']:.1f} m/s, {t['max_acc_m_s2']:.1f} m/s^2; {t['qp_solve_s']:.1f} s "
            f"of QP), {f} by the guidance law")  # fmt: skip


def _ci90_holds(h: dict[str, Any] | None, truth: Any) -> list[bool] | None:
    """Per parameter: the final estimate's 90 % credible interval holds the truth."""
    if h is None or h.get("credible_lower") is None:
        return None
    lo, hi = np.asarray(h["credible_lower"]), np.asarray(h["credible_upper"])
    return [bool(v) for v in (lo <= truth) & (truth <= hi)]


def markdown(r: dict[str, Any]) -> str:
    def vec(v: list[float]) -> str:
        return "[" + ", ".join(f"{x:+.2f}" for x in v) + "]"

    def num(x: float | None, fmt: str = ".3g") -> str:
        return "-" if x is None else format(x, fmt)

    truth = np.asarray(r["param_truth"])
    base = r.get("baseline") or {}
    pol = base.get("policy")
    rows = []
    for i, h in enumerate(r["per_step"]):
        b_plan = (base.get("planned") or {}).get("rmse_per_step") or []
        b_pol = (base.get(pol) or {}).get("rmse_per_step") or [] if pol else []
        extra = ""
        if pol:
            extra = (f" | {num(b_plan[i] if i < len(b_plan) else None, '.3f')}"
                     f" | {num(b_pol[i] if i < len(b_pol) else None, '.3f')}")  # fmt: skip
        if h is None:
            rows.append(f"| {i + 1} | - | - | - | - | - | - | -{extra} |")
            continue
        inside = np.all((np.asarray(h["lower"]) <= truth) & (truth <= np.asarray(h["upper"])))
        sd = "-" if h.get("sd") is None else vec(h["sd"]).replace("+", "")
        ci = "-"
        if h.get("credible_lower") is not None:
            lo, hi = np.asarray(h["credible_lower"]), np.asarray(h["credible_upper"])
            ci = f"{int(((lo <= truth) & (truth <= hi)).sum())}/{truth.size}"
        rows.append(
            f"| {i + 1} | v{h['version']} ({h['n_measurements']}) | {vec(h['xi'])} | {sd} "
            f"| {h['rmse']:.3f} | {ci} | {'yes' if inside else 'no'} | {num(h['criterion'])}"
            f"{extra} |"
        )
    head = ("| step | estimate (measurements) | parameters (prior SD) | posterior SD | RMSE "
            "| 90 % intervals holding the truth | truth inside the set-membership box "
            "| the PCE paper's eq. 9 (not an uncertainty) |")  # fmt: skip
    sep = "|---|---|---|---|---|---|---|---|"
    if pol:
        head += f" offline planner RMSE | offline {pol} RMSE |"
        sep += "---|---|"
    uav_lines = []
    for a, u in sorted(r["uav"].items()):
        c = r["legs"].get(a) or {}
        log_ = u.get("link_log", [])
        outs = [f"{st} from launch" if i == 0 else f"{st} at {t:.0f} s" for i, (t, st) in
                enumerate(log_)]  # fmt: skip
        uav_lines.append(
            f"- {a}: flew {num((u.get('distance_m') or 0) / 1000, '.2f')} km, battery left "
            f"{num(u.get('battery'), '.0%')}; {int(c.get('geodesic_legs', 0))} of "
            f"{int(c.get('legs', 0))} legs along the geodesic, {int(c.get('checkpoints', 0))} "
            f"flooded checkpoints added, {int(c.get('flooded_cells', 0))} "
            f"flooded cells inspected (straight legs between the same drops: "
            f"{int(c.get('straight_flooded_cells', 0))}); tour home "
            f"{num((c.get('home_distance_m') or 0) / 1000, '.2f')} km, "
            f"{int(c.get('home_flooded_cells', 0))} flooded cells (straight home: "
            f"{int(c.get('home_straight_flooded_cells', 0))}); ground link: "
            f"{', '.join(outs) or '-'}\n"
        )
    cut = "; ".join(
        f"{o['agent']} cut at {o['cut_s']:.0f} s, restored at {o.get('restored_s', float('nan')):.0f} s"
        for o in r["link_outages"]
    )  # fmt: skip
    quiet = "; ".join(
        f"{q['agent']} {q['from_s']:.0f}-" + ("end" if q["to_s"] is None else f"{q['to_s']:.0f} s")
        for q in r.get("silences") or []
    )
    nms = r.get("not_measured") or []
    nm = f"; not measured (the agent was down): {len(nms)}" if nms else ""
    if r.get("interrupted"):
        nm += " (INTERRUPTED: the report so far)"
    speed = f"speed-up {r['time_scale']:g}"
    for ch in r.get("clock_changes") or []:
        why = ("dropped late" if ch.get("reason") == "late"
               else f"{ch['lag_steps']} steps behind")  # fmt: skip
        speed += (
            f"; slowed to {ch['time_scale']:g} at {ch['at_mission_s']:.0f} s, {ch['agent']} {why}"
        )
    skipped = {a: v for a, v in (r.get("skipped_steps") or {}).items() if v}
    behind = (
        "- the machine did not keep up: " + ", ".join(f"{a} skipped steps {v}" for a, v in
                                                       sorted(skipped.items())) + "\n"
        if skipped else ""
    )  # fmt: skip
    return (
        f"# swarm sim: {r['agents']} agents x {r['steps']} steps on {r['scenario']}\n\n"
        f"- mission time {r['steps'] * 90 / 60:.1f} min in {r['wall_s']:.1f} s wall "
        f"({speed})\n{behind}"
        f"- measurements stored: {r['measurements_stored']} of {r['measurements_expected']}"
        f"{' made' if r.get('steps_not_flown') else ''}"
        f"{' (each exactly once)' if r['exactly_once'] else ''}; lost: {r['lost_measurements']}"
        f"{nm}\n"
        f"- drops stored: {r.get('drops_stored', 0)}; late (not at the planned cell in time): "
        f"{r.get('late_drops', 0)}\n"
        f"- joint plans: {agreement_line(r)}\n"
        f"- {quality_line(r)}\n"
        f"- {trajectory_line(r)}\n"
        f"- final estimate v{r['estimate_version']}: {vec(r['param_estimate'])} "
        f"({', '.join(r['param_names'])}; prior SDs), truth {vec(r['param_truth'])}\n"
        f"- parameter RMSE {r['param_rmse']:.3f} prior SD (the prior mean's: {r['prior_rmse']:.3f})\n"
        f"- flooded area under the UAVs' tracks: {num(r['coverage_pct'], '.1f')} %\n"
        f"- link outages: {cut or 'none'}; agents silent over {SILENT_S:g} s: {quiet or 'none'}; "
        f"events sent through a peer: {r['relayed_messages']}\n"
        f"- security: {_security_line(r.get('security') or {})}\n"
        + "".join(uav_lines)
        + f"- artifacts: {', '.join(r['artifacts'])}\n\n"
        + head
        + "\n"
        + sep
        + "\n"
        + "\n".join(rows)
        + "\n"
    )
