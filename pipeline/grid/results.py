"""``reports/grid.json``: the planners side by side with the study's published rows.

One self-describing document: the environment's version and placement rule with the blocked-cell
shares it gives, what every planner does and its parameters, how the parameters were chosen,
what the learned priors were learned from, the study's published rows (its learned policy; its
A* and SA*) and one section per evaluation (headline planners on the test maps; ablations on the
test maps; training maps; procedural maps), each with its command, maps, seeds, K values and the
summary rows of ``sql/grid_summary.sql`` (every planner, and its shares of fewer / equal / more
steps and both failed against SA*; ``sitcost grid summary --out <folder>`` prints every other
pairing). Only episodes of this environment version are ever read.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import duckdb
import numpy as np
import orjson

from pipeline.grid.env import ENV_VERSION, HORIZON, RADIUS, Instance, blockage_shares
from pipeline.grid.maps import SCALED_MAPS, TEST_MAPS, load_scaled_maps
from pipeline.grid.observant import ObservantPlanner
from pipeline.grid.protocol import episode_files, summary
from pipeline.grid.registry import make_planner

FORGETTING_RULE = (
    "sastar frees tagged stochastic cells once out of view on every side of the window (the "
    "spec's rule); sastar-study frees them only along the row just below the window, as the "
    "study's published code does (its one-edge rule, a bug), and reproduces the published SA* row"
)
PLACEMENT_RULE = (
    "the study's: each obstacle's top-left corner is drawn on the map padded by the window "
    "radius R with the margin (shake + side) measured inside the padded grid, i.e. uniform over "
    "[s, H - s) x [s, W - s) in map cells at R = shake = 5; squares cover the map's first rows "
    "and columns and overhang its bottom and right edges (cells outside the map ignored)"
)
SPEC_CHOICES = (
    "Kept as the spec has them, where the study's code differs (each moves success by at most "
    "about 0.015): cells outside the map are blocked (the study's A* counts them free); A* breaks "
    "f ties towards smaller h (the study's towards smaller g); the agent's own cell is always "
    "free to the search; success means reaching the goal before T_max (the study also counts "
    "reaching it at step T_max). Two rarer ones of the placement are kept too: an obstacle whose "
    "100 draws all fail is dropped (the study's code keeps it at its first draw), and the goal "
    "never counts as the free cell a pattern must cover."
)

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
        "the study's end-to-end learned policy (APPO, ~1e9 environment steps on a GPU): published "
        "success rates and mean episode lengths on the 28 test maps, 200 seeds per map and K "
        "(Skrynnik et al., PeerJ Computer Science 2022); decisions per second not published"
    ),
    "rows": STUDY_ROWS,
}

# The study's Table 1 (Skrynnik et al. 2022), success rate per K of its two planners.
STUDY_ASTAR = dict(zip(STUDY_K, (1.0, 0.38, 0.21, 0.15, 0.12, 0.10, 0.09, 0.08, 0.07), strict=True))
STUDY_SASTAR = dict(
    zip(STUDY_K, (1.0, 0.88, 0.80, 0.72, 0.65, 0.59, 0.54, 0.49, 0.45), strict=True)
)
STUDY_PLANNER_ROWS: dict[str, dict[str, Any]] = {
    "astar": {"published": "A*", "tolerance": 0.03, "success_rate": STUDY_ASTAR},
    "sastar-study": {"published": "SA*", "tolerance": 0.04, "success_rate": STUDY_SASTAR},
}
STUDY_PLANNER_NOTE = (
    "The study's Table 1 rows of A* and SA*; `astar` reproduces its A*, `sastar-study` (the "
    "published code's one-edge forgetting rule) its SA*."
)

REFERENCE_DESCRIPTIONS = {
    "astar": "A*: replans every step; every cell ever seen blocked stays blocked",
    "sastar": "SA*: cells in view take their status; cells seen free then blocked are free "
    "again once out of view, on every side of the window (the spec's rule)",
    "sastar-study": "SA* as the study's published code has it: tagged cells are freed only "
    "along the row just below the window (the study's one-edge rule); reproduces its SA* row",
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
        lines = f.read_text(encoding="utf-8").splitlines()
        tail = [ln for ln in lines if " configs x " in ln]
        best = [ast.literal_eval(ln[len("best: ") :]) for ln in lines if ln.startswith("best: ")]
        rounds.append({"round": f.stem, "setting": tail[0] if tail else "", "configs": configs,
                       "best": best[0] if best else None})  # fmt: skip
    return rounds


def confirmation(rounds: Sequence[dict[str, Any]], planner: str = "observant") -> dict[str, Any]:
    """Whether the last search round's best configuration is ``planner``'s parameters."""
    best = next((r["best"] for r in reversed(rounds) if r.get("best")), None)
    if best is None:
        return {"planner": planner, "chosen": None, "matches": None}
    chosen = {k: v for k, v in best.items() if k != "planner"}
    params = make_planner(planner)
    assert isinstance(params, ObservantPlanner)
    have = params.parameters()
    return {"planner": planner, "chosen": chosen,
            "planner_parameters": {k: have[k] for k in chosen if k in have},
            "matches": all(k in have and have[k] == v for k, v in chosen.items())}  # fmt: skip


def target_check(test: dict[str, Any], planner: str) -> list[dict[str, Any]]:
    """Per K: the planner against the study's policy (success at least, episodes shorter)."""
    mine = {r["k"]: r for r in test["rows"] if r["planner"] == planner}
    out = []
    for s in STUDY_ROWS:
        r = mine.get(s["k"])
        if r is None:
            continue
        out.append({
            "k": s["k"], "planner": planner, "episodes": r["episodes"],
            "success_rate": r["success_rate"], "study_success_rate": s["success_rate"],
            "margin": r["success_rate"] - s["success_rate"],
            "mean_steps": r["mean_steps"], "study_mean_steps": s["mean_steps"],
            "success_at_least_study": r["success_rate"] >= s["success_rate"],
            "shorter_than_study": r["mean_steps"] < s["mean_steps"],
            "decisions_per_s": r["decisions_per_s"],
            "at_least_1000_decisions_per_s": r["decisions_per_s"] >= 1000,
        })  # fmt: skip
    return out


def published_check(test: dict[str, Any]) -> list[dict[str, Any]]:
    """Per planner with a published row and K: ours against the study's Table 1."""
    out = []
    for planner, pub in STUDY_PLANNER_ROWS.items():
        mine = {r["k"]: r for r in test["rows"] if r["planner"] == planner}
        for k in STUDY_K:
            r = mine.get(k)
            if r is None:
                continue
            study = pub["success_rate"].get(k)
            gap = None if study is None else r["success_rate"] - study
            out.append({
                "k": k, "planner": planner, "published_planner": pub["published"],
                "episodes": r["episodes"], "success_rate": r["success_rate"],
                "study_success_rate": study, "difference": gap, "tolerance": pub["tolerance"],
                "within_tolerance": None if gap is None else abs(gap) <= pub["tolerance"],
            })  # fmt: skip
    return out


def study_planner_rows() -> dict[str, dict[str, Any]]:
    """The study's published planner rows, keyed by the planner of ours that reproduces each."""
    return {
        p: {"published": v["published"], "tolerance": v["tolerance"],
            "success_rate": {str(k): x for k, x in v["success_rate"].items()}}
        for p, v in STUDY_PLANNER_ROWS.items()
    }  # fmt: skip


def environment(seeds: int = 10, k: int = 100, maps_file: Path = SCALED_MAPS) -> dict[str, Any]:
    """The environment's version and placement rule, and the blocked-cell shares it gives on the
    test maps (mean over maps x seeds 0..seeds-1 at ``k``)."""
    doc: dict[str, Any] = {"env_version": ENV_VERSION, "placement": PLACEMENT_RULE,
                           "spec_choices": SPEC_CHOICES}  # fmt: skip
    if not maps_file.exists():
        return doc
    maps = load_scaled_maps(maps_file)
    shares = [blockage_shares(Instance(maps[n], s, k)) for n in TEST_MAPS for s in range(seeds)]
    doc["blocked_cells"] = {
        "maps": "the 28 test maps", "seeds": seeds, "k": k,
        "ever_blocked_share_of_free_cells": float(np.mean([e for e, _ in shares])),
        "blocked_at_one_moment_share_of_free_cells": float(np.mean([m for _, m in shares])),
        "note": "env version 1 (margin on the bare map) gave 0.695 and 0.316 (issue 17)",
    }  # fmt: skip
    return doc


def grid_report(
    sections: dict[str, dict[str, Any]],
    planners: Sequence[str],
    parameter_choice: dict[str, Any],
    learned: dict[str, Any] | None,
    headline: str,
    env: dict[str, Any],
) -> dict[str, Any]:
    """The whole ``reports/grid.json`` document."""
    doc: dict[str, Any] = {
        "title": "Stochastic grid: A*, SA*, the observant planners and the study's published rows",
        "env_version": ENV_VERSION,
        "environment": env,
        "horizon": HORIZON,
        "radius": RADIUS,
        "sastar_forgetting": FORGETTING_RULE,
        "planners": {p: planner_card(p) for p in planners},
        "headline_planner": headline,
        "study_policy": STUDY,
        "study_planners": {"note": STUDY_PLANNER_NOTE, "rows": study_planner_rows()},
        "parameter_choice": parameter_choice,
        "learned_priors": learned,
        **sections,
    }
    if "test" in sections:
        test = sections["test"]
        doc["target_check"] = target_check(test, headline)
        doc["published_check"] = published_check(test)
        # the flat form the report page draws (one row per planner and K, the published included)
        doc["maps"] = test["maps"]
        doc["seeds"] = [test["seeds"]["first"], test["seeds"]["last"], test["seeds"]["count"]]
        published = [
            {"planner": f"study-{v['published']}", "k": k, "success_rate": x}
            for v in STUDY_PLANNER_ROWS.values() for k, x in v["success_rate"].items()
        ]  # fmt: skip
        doc["summary"] = [*test["rows"], *({"planner": STUDY["name"], **r} for r in STUDY_ROWS),
                          *published]  # fmt: skip
    return doc


PARAMETER_CHOICE_NOTE = (
    "Chosen on environment version 2, on training maps only, never on the test maps "
    "(pipeline.grid.tune refuses them): 20 of the 113 training maps (every 5th of the scaled "
    "maps not in TEST_MAPS), seeds 1000..1009, K in {0, 50, 100, 150, 200} (1,000 episodes a "
    "configuration); the score is the success rate, then the mean episode length (make "
    "grid-tune). Round t1: wait x doubt at doubt_n 8; round t2: doubt x doubt_n at wait 5; "
    "round t3: doubt_run (walls seen blocked that many ticks on end are no longer doubted; 0 "
    "off) at t2's best. The last round's best is observant's choice (its doubt and doubt_n are also obs-explore's and "
    "obs-doubt's; obs-wait has observant's wait); 'confirmation' says whether the registered "
    "parameters are that best. doubt_in_view, doubt_always, risk (obs-risk 2), hysteresis "
    "(obs-hyst 0.1) and the learned planners' settings were not searched on this version."
)


def _section_if(out: Path, options: str, note: str, planners: Sequence[str] | None
                ) -> dict[str, Any] | None:  # fmt: skip
    files = episode_files(out)
    if not files:
        return None
    con = duckdb.connect()
    try:
        glob = [str(f) for f in files]
        maps, seeds, ks, names = (
            [r[0] for r in con.execute(
                f"select distinct {c} from read_parquet($g) order by 1", {"g": glob}
            ).fetchall()]
            for c in ("map", "seed", "k", "planner")
        )  # fmt: skip
    finally:
        con.close()
    chosen = [p for p in (planners or names) if p in names]
    first = ("astar", "sastar", "sastar-study")
    order = [p for p in first if p in chosen] + [p for p in chosen if p not in first]
    seeds_option = (
        str(len(seeds)) if seeds == list(range(len(seeds))) else ",".join(map(str, seeds))
    )
    command = (f"sitcost grid eval {options.format(seeds=seeds_option)} --report '' --jobs 2 "
               f"--out {out}")  # fmt: skip
    return section(out, command, maps, seeds, ks, order, note)


SECTION_SPECS = {
    "test": ("--maps test --seeds {seeds} --planners astar,sastar,sastar-study,observant,"
             "observant-learned", "the study's 28 test maps, K = 0..200 step 25: the headline "
             "planners (make grid-test)"),
    "ablations": ("--maps test --seeds {seeds} --planners sastar-costed,obs-risk,obs-wait,"
                  "obs-hyst,obs-explore,obs-doubt,obs-doubt-run,observant-learned-risk",
                  "the study's 28 test maps, K = 0..200 step 25: every ablation of ours "
                  "(make grid-ablations); compare them with sastar-costed (plays exactly like "
                  "sastar) on these seeds, not with the headline rows, which have more seeds"),
    "train": ("--maps train --seeds {seeds} --k 0,50,100,150,200 --planners sastar,observant",
              "off the test maps: the 113 scaled maps the study trained on (make grid-offmap)"),
    "procedural": ("--maps random:64x64:0.3:30:5000 --seeds {seeds} --k 0,100,200 "
                   "--planners sastar,observant",
                   "off the test maps: 30 procedural 64 x 64 maps of density 0.3 (map seeds "
                   "5000..5029; make grid-offmap)"),
}  # fmt: skip


def build_report(
    folders: Mapping[str, Path], tuning: Path, learned_info: Path,
    planners: Sequence[str] | None, headline: str, env: dict[str, Any] | None = None,
    bench: Path | None = None,
) -> dict[str, Any]:  # fmt: skip
    """``reports/grid.json`` from the episode folders of the evaluations (``SECTION_SPECS``
    names; a missing or empty folder leaves its section out); ``bench``: the speed figures of
    ``bench/bench_grid.py --json``, left out when that file does not exist."""
    sections: dict[str, dict[str, Any]] = {}
    for key, out in folders.items():
        options, note = SECTION_SPECS[key]
        s = _section_if(out, options, note, planners)
        if s is not None:
            sections[key] = s
    names = list(dict.fromkeys(p for s in sections.values() for p in s["planners"]))
    learned = orjson.loads(learned_info.read_bytes()) if learned_info.exists() else None
    rounds = tuning_rounds(tuning)
    choice = {"note": PARAMETER_CHOICE_NOTE, "confirmation": confirmation(rounds),
              "rounds": rounds}  # fmt: skip
    doc = grid_report(sections, names, choice, learned, headline,
                      environment() if env is None else env)  # fmt: skip
    doc["speed"] = orjson.loads(bench.read_bytes()) if bench and bench.exists() else None
    return doc
