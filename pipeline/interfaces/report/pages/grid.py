"""The grid testbed page: success rate and episode length per planner against K (grid.json)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from markupsafe import Markup

from pipeline.interfaces.report import svg
from pipeline.interfaces.report.context import json_notice, num_or_none
from pipeline.interfaces.report.render import figure, heading, page, para, row, table


def grid_page(doc: dict[str, Any] | None, why: str, path: Path) -> str:
    """Success rate and episode length per planner against K, from grid.json."""
    if doc is None:
        return page("Grid testbed", json_notice(path, why, "make grid-study"))
    rows: dict[tuple[float, str], dict[str, Any]] = {}
    for r in doc.get("summary", []) if isinstance(doc.get("summary"), list) else []:
        if (
            isinstance(r, dict)
            and isinstance(r.get("k"), int | float)
            and isinstance(r.get("planner"), str)
        ):
            rows.setdefault((float(r["k"]), r["planner"]), r)  # one row per versus: keep one
    if not rows:
        return page("Grid testbed", para(f"{path.name} has no summary rows."))
    planners = sorted({p for _, p in rows})
    body = para(
        f"Environment version {doc.get('env_version', '?')}; maps: "
        f"{len(doc.get('maps', []))}; seeds: {doc.get('seeds', '?')}; "
        f"horizon {doc.get('horizon', '?')}. Rows named study-* are the study's "
        "published figures."
    )
    env = doc.get("environment")
    cells = env.get("blocked_cells") if isinstance(env, dict) else None
    if isinstance(cells, dict):
        body += para(
            f"Stochastic obstacles at K = {cells.get('k', '?')}: share of free cells "
            f"ever blocked in an episode {_share(cells.get('ever_blocked_share_of_free_cells'))}"
            f", blocked at one moment "
            f"{_share(cells.get('blocked_at_one_moment_share_of_free_cells'))}."
        )
    figs = []
    for key, label in (("success_rate", "success rate"), ("mean_steps", "mean episode steps")):
        series = []
        for i, p in enumerate(planners):
            pts = tuple(
                sorted(
                    (k, float(r[key]))
                    for (k, q), r in rows.items()
                    if q == p and isinstance(r.get(key), int | float)
                )
            )
            if pts:
                series.append(svg.Series(p, pts, svg.PALETTE[i % len(svg.PALETTE)], markers=True))
        if series:
            xs = [x for s in series for x, _ in s.points]
            ys = [y for s in series for _, y in s.points]
            figs.append(
                figure(
                    svg.line_chart(
                        series,
                        svg.axis(xs, "K (stochastic obstacles)"),
                        svg.axis(ys, label, [0.0]),
                        f"{label} against K",
                        width=560,
                        height=300,
                    )
                )
            )
    body += row(*figs)
    cols = ["k", "planner", "episodes", "success_rate", "mean_steps", "optimal_share"]
    body += table(
        cols,
        [
            [num_or_none(r.get(c)) if c != "planner" else r.get(c) for c in cols]
            for _, r in sorted(rows.items())
        ],
    )
    checks = (
        ("published_check", "Ours against the study's published planner rows",
         ["k", "planner", "published_planner", "episodes", "success_rate",
          "study_success_rate", "difference", "tolerance", "within_tolerance"]),
        ("target_check", "The headline planner against the study's learned policy",
         ["k", "planner", "episodes", "success_rate", "study_success_rate", "margin",
          "mean_steps", "study_mean_steps", "decisions_per_s"]),
    )  # fmt: skip
    for key, title, cols in checks:
        found = (
            [r for r in doc.get(key, []) if isinstance(r, dict)]
            if isinstance(doc.get(key), list)
            else []
        )
        if found:
            body += heading(title) + table(
                cols, [[_check_cell(r.get(c)) for c in cols] for r in found]
            )
    study = doc.get("study_planners")
    if isinstance(study, dict) and isinstance(study.get("note"), str):
        body += para(study["note"])
    for key, title in _GRID_SECTIONS:
        sec = doc.get(key)
        if isinstance(sec, dict) and isinstance(sec.get("rows"), list):
            body += heading(title) + _grid_section(sec)
    body += _grid_choice(doc.get("parameter_choice")) + _grid_speed(doc.get("speed"))
    return page("Grid testbed", body)


_GRID_SECTIONS = (
    ("test", "Success rate per K: the headline planners on the test maps"),
    ("ablations", "Success rate per K: the ablations on the test maps"),
    ("train", "Success rate per K off the test maps: training maps"),
    ("procedural", "Success rate per K off the test maps: procedural maps"),
)  # grid.json's evaluations, each drawn as one planner x K table


def _grid_section(sec: dict[str, Any]) -> Markup:
    """One evaluation of grid.json: its setting, then success rate (episodes) per planner x K."""
    rows = [r for r in sec["rows"] if isinstance(r, dict)]
    ks = sorted({r["k"] for r in rows if isinstance(r.get("k"), int)})
    cells = {(r.get("planner"), r.get("k")): r for r in rows}
    planners = [p for p in sec.get("planners", []) if isinstance(p, str)]
    given = sec.get("seeds")
    seeds: dict[str, Any] = given if isinstance(given, dict) else {}
    text = (
        f"{sec.get('note', '')}; {len(sec.get('maps', []))} maps, seeds "
        f"{seeds.get('first', '?')}..{seeds.get('last', '?')}; command: {sec.get('command', '?')}"
    )
    out = []
    for p in planners:
        line: list[object] = [p]
        for k in ks:
            r = cells.get((p, k))
            ok = r is not None and isinstance(r.get("success_rate"), int | float)
            line.append(f"{r['success_rate']:.3f} ({r.get('episodes')})" if ok and r else None)
        out.append(line)
    return para(text) + table(["planner", *(f"K={k}" for k in ks)], out, scroll=True)


def _grid_choice(choice: object) -> Markup:
    """How the parameters were chosen, and whether the search's best is what the planner uses."""
    if not isinstance(choice, dict):
        return Markup("")
    body = heading("Parameter choice (training maps only)") + para(str(choice.get("note", "")))
    conf = choice.get("confirmation")
    if isinstance(conf, dict) and conf.get("chosen") is not None:
        body += para(
            f"Best of the last round: {conf.get('chosen')}; {conf.get('planner')} uses "
            f"{conf.get('planner_parameters')}: "
            f"{'the same' if conf.get('matches') else 'NOT the same'}."
        )
    rounds = [r for r in choice.get("rounds", []) if isinstance(r, dict)]
    rows = [[r.get("round"), str(c.get("config")), c.get("success"), c.get("mean_steps")]
            for r in rounds for c in r.get("configs", []) if isinstance(c, dict)]  # fmt: skip
    if rows:
        body += table(["round", "configuration", "success", "mean steps"], rows, scroll=True)
    return body


def _per_s(v: object) -> str | None:
    return f"{v:,.0f}" if isinstance(v, int | float) and not isinstance(v, bool) else None


def _grid_speed(speed: object) -> Markup:
    """The decisions per second of bench/bench_grid.py, when grid.json has them."""
    if not isinstance(speed, dict) or not isinstance(speed.get("planners"), dict):
        return Markup("")
    rows = [[n, r.get("episodes"), r.get("decisions"), _per_s(r.get("decisions_per_s")),
             _per_s(r.get("decisions_per_s_total")),
             num_or_none(r.get("expansions_per_decision"))]
            for n, r in speed["planners"].items() if isinstance(r, dict)]  # fmt: skip
    text = f"{speed.get('command', '')}: {speed.get('episodes', '')}; {speed.get('machine', '')}"
    return (
        heading("Decisions per second (one core)")
        + para(text)
        + table(
            [
                "planner",
                "episodes",
                "decisions",
                "dec/s (env excluded)",
                "dec/s (env included)",
                "expansions/decision",
            ],
            rows,
        )
    )


def _share(v: object) -> str:
    return f"{100 * v:.1f}%" if isinstance(v, int | float) and not isinstance(v, bool) else "?"


def _check_cell(v: object) -> object:
    """A check table's cell: numbers and names as they are, a verdict as yes / no, else none."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    return v if isinstance(v, int | float | str) else None
