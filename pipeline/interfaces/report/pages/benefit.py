"""The planning-benefit page: planners against the oracle, the learning curve, held-out errors
and the paper's findings (learning.json)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from markupsafe import Markup

from pipeline.core.errors import SitcostError
from pipeline.interfaces.report import svg, svg_spans
from pipeline.interfaces.report.context import json_notice, num_or_none
from pipeline.interfaces.report.render import figure, heading, page, para, table
from pipeline.studies.learning.report import (
    NEGLIGIBLE_GAIN,
    CurvePoint,
    Gain,
    LoopPoint,
    PlannerRow,
    PlanningBenefit,
    Share,
    parse_report,
)


def benefit_page(doc: dict[str, Any] | None, why: str, path: Path) -> str:
    """Planning benefit, learning curve and held-out errors, from learning.json."""
    if doc is None:
        return page("Planning benefit", json_notice(path, why, "make learning"))
    try:
        rep = parse_report(doc, str(path))
    except SitcostError as exc:
        return page("Planning benefit", json_notice(path, str(exc), "make learning"))
    body = _benefit_parts(rep["planning_benefit"], rep["training"])
    body += _curve_parts(rep["learning_curve"])
    body += _loop_parts(rep["loop_modes"])
    sm = rep["situation_matters"]
    rows = [
        [k, *[num_or_none(sm[k].get(m)) for m in ("mae", "rmse", "median_relative_error")]]
        for k in ("trees", "lookup", "arc_mean", "hour_of_week_mean")
        if isinstance(sm.get(k), dict)
    ]
    body += (
        heading("Situation matters: held-out traversals")
        + para(
            f"{sm.get('heldout_traversals', '?')} traversals of "
            f"{sm.get('heldout_traces', '?')} held-out traces, predicted by trees "
            f"fitted on {sm.get('train_traces', '?')} traces."
        )
        + table(["predictor", "MAE", "RMSE", "median relative error"], rows)
    )
    ours, paper = rep["summary"]["ours"], rep["summary"]["paper"]
    body += heading("Beside the paper") + table(
        ["figure", "paper", "ours"],
        [[k, num_or_none(paper.get(k)), num_or_none(ours.get(k))] for k in sorted(ours)],
    )
    sched = rep["findings"].get("schedule", [])
    if sched:
        body += heading("The schedule as learned") + para(
            "Each rule of the world's schedule: the mean learned weight of its arcs with a tree, "
            "in the middle of its window and six hours away (goal and prior arc unknown)."
        )
        body += table(
            ["rule", "slowdown", "arcs", "inside", "weight", "outside", "weight", "ratio"],
            [
                [
                    r.get("rule"),
                    num_or_none(r.get("slowdown")),
                    r.get("arcs_with_trees"),
                    r.get("inside", {}).get("when"),
                    num_or_none(r.get("inside", {}).get("mean_weight")),
                    r.get("outside", {}).get("when"),
                    num_or_none(r.get("outside", {}).get("mean_weight")),
                    num_or_none(r.get("ratio")),
                ]
                for r in sched
            ],
        )
    checks = rep["findings"].get("paper", {}).get("checks", {})
    body += heading("The paper's findings")
    body += (
        table(["check", "holds"], [[k, bool(v)] for k, v in sorted(checks.items())])
        if checks
        else para("No check applies to this world (they name the exposition world's corridors).")
    )
    if rep["command"]:
        body += heading("Reproduce") + para(
            f"sitcost --data {rep['dataset']} train "
            + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in sorted(rep["training"].items()))
            + f"; then {rep['command']} ({rep['seconds']} s)."
        )
    return page("Planning benefit and learning curve", body)


def _share_text(share: Share) -> str:
    if share["share"] is None:
        return "no gain"
    ci = share["ci95"]
    return f"{share['share']:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")


def _gain_text(gain: Gain) -> str:
    lo, hi = gain["ci95"]
    return f"{gain['seconds']:.2f} [{lo:.2f}, {hi:.2f}] ({gain['of_trip']:.2%} of a trip)"


def _benefit_parts(pb: PlanningBenefit, training: dict[str, Any]) -> Markup:
    sim, model = pb["simulation"], pb["true_model"]
    names = [r["planner"] for r in sim["rows"]]
    out = para(
        f"{sim['tasks']} tasks x {sim['runs_per_task']} runs executed in the simulator with the "
        "routes of each planner (common random numbers), and the routes of "
        f"{model['tasks']} tasks priced under the true model (no execution noise). Training: "
        f"trees for arcs with at least {training.get('min_events', '?')} events, prior "
        f"{training.get('prior', '?')!s} for the others. The share is of the oracle's "
        "improvement over default costs, with a 95% bootstrap interval over tasks."
    )
    gains = {"simulated": sim["oracle_gain"], "under the true model": model["oracle_gain"]}
    out += para(
        "The oracle's gain over default costs, seconds per task: "
        + "; ".join(f"{_gain_text(g)} {m}" for m, g in gains.items())
        + "."
    )
    unresolved = [m for m, g in gains.items() if not g["resolved"]]
    if unresolved:
        out += para(
            "No situation-dependent gain to share ("
            + ", ".join(unresolved)
            + f"): the oracle's interval reaches 0 or its gain is under {NEGLIGIBLE_GAIN:.1%} of a "
            "trip, so on this dataset knowing the situation does not change the best routes "
            "measurably, and every share there is a ratio of noise."
        )
    out += _saved_parts(pb)
    by_model = {r["planner"]: r for r in model["rows"]}
    by_adj = {r["planner"]: r for r in pb["simulation_adjusted"]["rows"]}
    moved_sim, moved_model = sim.get("rerouted", {}), model.get("rerouted", {})

    def share(table_rows: dict[str, PlannerRow], moved: dict[str, int], k: str) -> str:
        if k not in table_rows:
            return ""
        if k != "default" and moved.get(k) == 0:
            return "same routes as default"
        return _share_text(table_rows[k]["share"])

    by_sim = {r["planner"]: r for r in sim["rows"]}
    out += table(
        [
            "planner",
            "tasks rerouted (sim / true model)",
            "mean s (sim)",
            "share (sim)",
            "share (sim, adjusted)",
            "mean s (true model)",
            "share (true model)",
        ],
        [
            [
                k,
                _moved_text(moved_sim.get(k), moved_model.get(k)),
                by_sim[k]["mean_travel_s"],
                share(by_sim, moved_sim, k),
                share(by_adj, moved_sim, k),
                by_model[k]["mean_travel_s"] if k in by_model else None,
                share(by_model, moved_model, k),
            ]
            for k in names
        ],
    )
    out += para(
        "learned = the lookup's expected weights; learned_flat = the same trees with the paper's "
        "weight 1.0 for arcs without one; cautious / explore = expected weight plus / minus one "
        "standard error; arc_mean and hour_of_week = per-arc (hour-of-week) mean weights. "
        "Share of the learned planner's improvement over the per-arc mean, of the oracle's: "
        + _share_text(pb["situation_dependent_share"])
        + ". Adjusted: the same runs with a "
        + pb["adjustment"]["estimator"]
        + f" (beta {pb['adjustment']['beta']:.3f})."
    )
    out += table(
        ["situation", "runs", *names],
        [
            [r["situation"], r["runs"], *[r["mean_travel_s"].get(k) for k in names]]
            for r in pb["by_situation"]
        ],
    )
    return out


_SAVED_MEASURES = (
    ("simulation", "simulated", "#9aa7b4"),
    ("simulation_adjusted", "simulated, adjusted", "#1f5fd6"),
    ("true_model", "under the true model", "#15a34a"),
)  # (table, legend, colour) of the seconds-saved figure


def _moved_text(sim: int | None, model: int | None) -> str | None:
    if sim is None and model is None:
        return None
    return f"{'?' if sim is None else sim} / {'?' if model is None else model}"


def _saved_of(row: PlannerRow, default: PlannerRow) -> svg_spans.Estimate:
    """A row's seconds saved against default costs (reports without intervals: the point)."""
    saved = row.get("saved")
    if saved is None:
        return svg_spans.Estimate(float(default["mean_travel_s"]) - float(row["mean_travel_s"]))
    lo, hi = saved["ci95"]
    return svg_spans.Estimate(float(saved["seconds"]), float(lo), float(hi))


def _saved_parts(pb: PlanningBenefit) -> Markup:
    """Seconds saved per task against default costs, every planner with its intervals; where
    the learned lookup never routes otherwise than default costs, that said in words."""
    tables = {key: pb[key] for key, _, _ in _SAVED_MEASURES}  # type: ignore[literal-required]
    names = [r["planner"] for r in pb["simulation"]["rows"] if r["planner"] != "default"]
    series = []
    for key, legend, colour in _SAVED_MEASURES:
        rows = {r["planner"]: r for r in tables[key]["rows"]}
        if "default" not in rows:
            continue
        series.append(
            svg_spans.EstimateSeries(
                legend,
                colour,
                tuple(_saved_of(rows[k], rows["default"]) if k in rows else None for k in names),
            )
        )
    out = Markup("")
    moved = [pb["simulation"].get("rerouted"), pb["true_model"].get("rerouted")]
    if all(m is not None and m.get("learned") == 0 for m in moved):
        out += para(
            f"The learned lookup plans the same route as default costs on every task "
            f"({pb['simulation']['tasks']} simulated, {pb['true_model']['tasks']} under the true "
            "model): on this dataset learning changes no route, so it saves no time and there is "
            "no share of an improvement to give. Its times below differ from default costs' only "
            "by run noise."
        )
    intervals = all("saved" in r for s in tables.values() for r in s["rows"])
    caption = (
        "Mean seconds saved per task against default costs (right of 0: faster), with 95% "
        "bootstrap intervals over tasks; simulated runs plain and regression-adjusted, and the "
        "routes priced under the true model."
    )
    if not intervals:
        caption += " This learning.json has no intervals (rerun make learning): points only."
    out += figure(
        svg_spans.interval_chart(
            names,
            series,
            "Seconds saved per task against default costs",
            "seconds saved per task",
            unit=" s",
        ),
        caption,
    )
    return out


def _loop_parts(points: list[LoopPoint]) -> Markup:
    if not points:
        return Markup("")
    out = heading("The learning loop in each planner mode") + para(
        "The loop from the dataset's first traces, its new runs planned in each mode (the same "
        "runs and seeds for every mode); after each round the lookup is measured with the mean "
        "planner under the true model (share of the oracle's improvement)."
    )
    return out + table(
        ["mode", "round", "traces", "arcs with trees", "share (true model)"],
        [
            [p["mode"], p["round"], p["traces"], p["arcs_with_trees"], _share_text(p["true_model"])]
            for p in points
        ],
    )


def _curve_parts(curve: list[CurvePoint]) -> Markup:
    if not curve:
        return Markup("")
    colours = {"learned": "#15a34a", "learned_flat": "#d62728", "arc_mean": "#1f5fd6"}
    out = heading("Learning curve")
    for measure, label in (("true_model", "under the true model"), ("simulation", "simulated")):
        series = []
        for name, colour in colours.items():
            pts, band = [], []
            for p in curve:
                r = next((r for r in p[measure] if r["planner"] == name), None)  # type: ignore[literal-required]
                if r is None or r["share"]["share"] is None:
                    continue
                pts.append((float(p["traces"]), float(r["share"]["share"])))
                ci = r["share"]["ci95"]
                if ci:
                    band.append((float(p["traces"]), float(ci[0]), float(ci[1])))
            if pts:
                series.append(svg.Series(name, tuple(pts), colour, tuple(band), markers=True))
        if not series:
            continue
        xs = [x for s_ in series for x, _ in s_.points]
        ys = [y for s_ in series for _, y in s_.points] + [
            v for s_ in series for _, lo, hi in s_.band for v in (lo, hi)
        ]
        out += figure(
            svg.line_chart(
                series,
                svg.axis(xs, "training traces", [0.0]),
                svg.axis(ys, "share of the oracle's improvement", [0.0, 1.0]),
                f"Share of the oracle's improvement against training traces, {label}",
                width=700,
                height=320,
            )
        )
    names = [
        r["planner"] for r in curve[0]["true_model"] if r["planner"] not in ("default", "oracle")
    ]
    out += table(
        ["traces", "arcs with trees", "arcs pooled"]
        + [f"{n} (true model)" for n in names]
        + [f"{n} (sim)" for n in names]
        + [f"{n} (sim, adjusted)" for n in names],
        [
            [
                p["traces"],
                p["arcs_with_trees"],
                p["arcs_pooled"],
                *[
                    _share_text(next(r["share"] for r in p["true_model"] if r["planner"] == n))
                    for n in names
                ],
                *[
                    _share_text(next(r["share"] for r in p["simulation"] if r["planner"] == n))
                    for n in names
                ],
                *[
                    _share_text(
                        next(r["share"] for r in p["simulation_adjusted"] if r["planner"] == n)
                    )
                    for n in names
                ],
            ]
            for p in curve
        ],
    )
    return out
