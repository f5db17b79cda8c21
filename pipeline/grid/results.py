"""``reports/grid.json``: the planners side by side with the study's learned policy (issue 7).

One self-describing document: what every planner does and its parameters, how the parameters
were chosen, what the learned priors were learned from, the study's published figures, and one
section per evaluation (test maps; training maps; procedural maps), each with its command, maps,
seeds, K values and the summary rows of ``sql/grid_summary.sql`` (every planner, and its shares
of fewer / equal / more steps and both failed against SA*; ``sitcost grid summary --out <folder>``
prints every other pairing).
"""

from __future__ import annotations

import ast
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pipeline.grid.env import HORIZON, RADIUS
from pipeline.grid.observant import ObservantPlanner
from pipeline.grid.planners import make_planner
from pipeline.grid.protocol import summary

FORGETTING_RULE = "SA* frees tagged stochastic cells once out of view on every side of the window"

STUDY_K = (0, 25, 50, 75, 100, 125, 150, 175, 200)
STUDY_SUCCESS = (0.93, 0.93, 0.90, 0.82, 0.74, 0.65, 0.57, 0.51, 0.45)
STUDY_STEPS = (96, 120, 157, 200, 243, 279, 309, 335, 353)
STUDY_ROWS: list[dict[str, Any]] = [
    {"k": k, "success_rate": s, "mean_steps": n, "decisions_per_s": None}
    for k, s, n in zip(STUDY_K, STUDY_SUCCESS, STUDY_STEPS, strict=True)
]
STUDY: dict[str, Any] = {
    "name": "study-policy",
    "description": (
        "the study's end-to-end learned policy (PPO, ~1e9 environment steps on a GPU): published "
        "success rates and mean episode lengths on the 28 test maps, 200 seeds per map and K "
        "(Skrynnik et al., PeerJ Computer Science 2022); decisions per second not published"
    ),
    "rows": STUDY_ROWS,
}

REFERENCE_DESCRIPTIONS = {
    "astar": "A*: replans every step; every cell ever seen blocked stays blocked",
    "sastar": "SA*: cells in view take their status; cells seen free then blocked are free "
    "again once out of view (" + FORGETTING_RULE + ")",
}


def planner_card(name: str) -> dict[str, Any]:
    """A planner's description and parameters."""
    p = make_planner(name)
    if isinstance(p, ObservantPlanner):
        return {"description": p.description, "parameters": p.parameters()}
    return {"description": REFERENCE_DESCRIPTIONS.get(name, type(p).__doc__ or ""),
            "parameters": {}}  # fmt: skip


def section(
    out: Path, command: str, maps: Sequence[str], seeds: Sequence[int], ks: Sequence[int],
    planners: Sequence[str], note: str,
) -> dict[str, Any]:  # fmt: skip
    """One evaluation: its setting and the summary rows over the episodes in ``out``."""
    rows = summary(out, planners)
    per_planner: dict[tuple[int, str], dict[str, Any]] = {}
    for r in rows:
        key = (int(r["k"]), str(r["planner"]))
        base = per_planner.setdefault(key, {c: r[c] for c in (
            "k", "planner", "episodes", "success_rate", "mean_steps", "optimal_share",
            "decisions_per_s", "decisions_per_s_total", "expansions_per_decision")})  # fmt: skip
        if r["versus"] == "sastar":
            for c in ("fewer_share", "equal_share", "more_share", "both_failed_share"):
                base[f"{c}_vs_sastar"] = r[c]
    return {
        "note": note,
        "command": command,
        "episodes_folder": str(out),
        "maps": list(maps),
        "seeds": {"first": min(seeds), "last": max(seeds), "count": len(seeds)},
        "k": list(ks),
        "planners": list(planners),
        "rows": sorted(per_planner.values(), key=lambda r: (r["k"], planners.index(r["planner"]))),
    }


def tuning_rounds(folder: Path) -> list[dict[str, Any]]:
    """The parameter-search rounds logged by ``pipeline.grid.tune`` (``t*.txt``), in order."""
    rounds = []
    for f in sorted(folder.glob("t*.txt"), key=lambda p: int(p.stem[1:])):
        configs = []
        for line in f.read_text(encoding="utf-8").splitlines():
            if not line.startswith("{"):
                continue
            cfg_text, rest = line.split("}  success ", 1)
            success, steps, *per_k = rest.replace("steps ", "").replace("per K ", "").split()
            configs.append({"config": ast.literal_eval(cfg_text + "}"),
                            "success": float(success), "mean_steps": float(steps),
                            "success_per_k": [float(v) for v in per_k]})  # fmt: skip
        tail = [ln for ln in f.read_text(encoding="utf-8").splitlines() if " configs x " in ln]
        rounds.append({"round": f.stem, "setting": tail[0] if tail else "", "configs": configs})
    return rounds


def target_check(test: dict[str, Any], planner: str) -> list[dict[str, Any]]:
    """Per K: the planner against the study's policy (success at least, episodes shorter)."""
    mine = {r["k"]: r for r in test["rows"] if r["planner"] == planner}
    out = []
    for s in STUDY_ROWS:
        r = mine.get(s["k"])
        if r is None:
            continue
        out.append({
            "k": s["k"], "planner": planner,
            "success_rate": r["success_rate"], "study_success_rate": s["success_rate"],
            "mean_steps": r["mean_steps"], "study_mean_steps": s["mean_steps"],
            "success_at_least_study": r["success_rate"] >= s["success_rate"],
            "shorter_than_study": r["mean_steps"] < s["mean_steps"],
            "decisions_per_s": r["decisions_per_s"],
            "at_least_1000_decisions_per_s": r["decisions_per_s"] >= 1000,
        })  # fmt: skip
    return out


def grid_report(
    sections: dict[str, dict[str, Any]],
    planners: Sequence[str],
    parameter_choice: dict[str, Any],
    learned: dict[str, Any] | None,
    reference: dict[str, Any] | None,
    headline: str,
) -> dict[str, Any]:
    """The whole ``reports/grid.json`` document."""
    doc: dict[str, Any] = {
        "title": "Stochastic grid: A*, SA*, the observant planners and the study's learned policy",
        "horizon": HORIZON,
        "radius": RADIUS,
        "sastar_forgetting": FORGETTING_RULE,
        "planners": {p: planner_card(p) for p in planners},
        "headline_planner": headline,
        "study_policy": STUDY,
        "parameter_choice": parameter_choice,
        "learned_priors": learned,
        **sections,
    }
    if "test" in sections:
        test = sections["test"]
        doc["target_check"] = target_check(test, headline)
        # the flat form the report page draws (one row per planner and K, the study's included)
        doc["maps"] = test["maps"]
        doc["seeds"] = [test["seeds"]["first"], test["seeds"]["last"], test["seeds"]["count"]]
        doc["summary"] = [*test["rows"], *({"planner": STUDY["name"], **r} for r in STUDY_ROWS)]
    if reference is not None:
        doc["reference_200_seeds"] = reference
    return doc


PARAMETER_CHOICE_NOTE = (
    "Chosen on training maps only, never on the test maps: a coordinate-wise grid search "
    "(pipeline.grid.tune) on 20 of the 113 training maps (every 5th of the scaled maps not in "
    "TEST_MAPS), seeds 1000..1009, K in {50, 100, 150} (rounds t1, t2) and {0, 50, 100, 150} "
    "(rounds t3..t8; t8 for the learned planner, with priors learned on those 20 maps from seeds "
    "10000..10002); the score is the success rate, then the mean episode length. Values within "
    "noise of the best (about +-0.015 at 800 episodes) were settled towards fewer ideas. "
    "Single-idea planners take the value chosen for the combination where it was searched "
    "(doubt 6, doubt_n 8, wait 5); obs-risk (2) and obs-hyst (0.1) take the values that did "
    "best in rounds t4/t5 and t7 (neither helped the combination)."
)


def _section_if(out: Path, command: str, note: str, planners: Sequence[str] | None
                ) -> dict[str, Any] | None:  # fmt: skip
    if not out.is_dir() or not any(out.glob("part-*.parquet")):
        return None
    import duckdb

    con = duckdb.connect()
    try:
        glob = str(out / "part-*.parquet")
        maps, seeds, ks, names = (
            [r[0] for r in con.execute(
                f"select distinct {c} from read_parquet($g) order by 1", {"g": glob}
            ).fetchall()]
            for c in ("map", "seed", "k", "planner")
        )  # fmt: skip
    finally:
        con.close()
    chosen = [p for p in (planners or names) if p in names]
    order = [p for p in ("astar", "sastar") if p in chosen] + [
        p for p in chosen if p not in ("astar", "sastar")
    ]
    return section(out, command, maps, seeds, ks, order, note)


def build_report(
    test: Path, train: Path, procedural: Path, tuning: Path, learned_info: Path,
    previous: Path, planners: Sequence[str] | None, headline: str,
) -> dict[str, Any]:  # fmt: skip
    """``reports/grid.json`` from the episode folders of the three evaluations; the A*/SA*
    results of the 200-seed run are kept from ``previous`` (the report being replaced)."""
    import orjson

    sections: dict[str, dict[str, Any]] = {}
    ev = "sitcost grid eval --planners <each> --report '' --jobs 2"
    specs = (
        ("test", test, f"{ev} --maps test --seeds 50 --out {test}",
         "the study's 28 test maps, K = 0..200 step 25, seeds 0..49"),
        ("training_check", train, f"{ev} --maps all --maps-file <a YAML of the 113 training "
         f"maps> --seeds 10 --k 0,50,100,150,200 --out {train}",
         "the 113 scaled maps the study trained on (not the test maps), seeds 0..9"),
        ("procedural_check", procedural, f"{ev} --maps random:64x64:0.3:30:5000 --seeds 10 "
         f"--out {procedural}", "30 procedural 64 x 64 maps of density 0.3 (map seeds "
         "5000..5029), seeds 0..9"),
    )  # fmt: skip
    for key, out, command, note in specs:
        s = _section_if(out, command, note, planners)
        if s is not None:
            sections[key] = s
    reference = None
    if previous.exists():
        old = orjson.loads(previous.read_bytes())
        reference = old.get("reference_200_seeds") or (
            {k: old[k] for k in ("command", "seeds", "k", "planners", "summary") if k in old}
            if "summary" in old else None
        )  # fmt: skip
    names = list(dict.fromkeys(p for s in sections.values() for p in s["planners"]))
    learned = orjson.loads(learned_info.read_bytes()) if learned_info.exists() else None
    choice = {"note": PARAMETER_CHOICE_NOTE, "rounds": tuning_rounds(tuning)}
    return grid_report(sections, names, choice, learned, reference, headline)
