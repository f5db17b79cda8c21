"""Shares of the oracle's improvement with bootstrap intervals over tasks, plain and
regression-adjusted (a control variate per simulated run)."""

from __future__ import annotations

import numpy as np

from pipeline.studies.learning.report import (
    NEGLIGIBLE_GAIN,
    Adjustment,
    Gain,
    PlannerRow,
    Saved,
    Share,
)


def captured(default: np.ndarray, learned: np.ndarray, oracle: np.ndarray) -> float | None:
    """Share of the oracle's improvement over default costs that ``learned`` achieves."""
    gain = float(default.mean() - oracle.mean())
    return round(float(default.mean() - learned.mean()) / gain, 4) if gain > 0 else None


_BOOTSTRAP = 1000  # resamples of the tasks for the intervals
ORDER = (
    "default",
    "arc_mean",
    "hour_of_week",
    "learned_flat",
    "learned",
    "cautious",
    "explore",
    "oracle",
)


def share_ci(
    default: np.ndarray,
    x: np.ndarray,
    oracle: np.ndarray,
    repeats: int,
    seed: int,
    baseline: np.ndarray | None = None,
) -> Share:
    """The share of (base - oracle) that (base - x) is, base = ``baseline`` or ``default``,
    with a 95% percentile interval from resampling tasks (their ``repeats`` runs together;
    the same resamples for every planner: common random numbers)."""
    base = default if baseline is None else baseline
    b, v, o = (a.reshape(-1, repeats).mean(axis=1) for a in (base, x, oracle))
    gain = float(b.mean() - o.mean())
    if gain <= 0:
        return {"share": None, "ci95": None}
    idx = np.random.default_rng(seed).integers(b.size, size=(_BOOTSTRAP, b.size))
    bb, vb, ob = b[idx].mean(axis=1), v[idx].mean(axis=1), o[idx].mean(axis=1)
    ok = bb - ob > 0
    shares = (bb[ok] - vb[ok]) / (bb[ok] - ob[ok])
    lo, hi = np.percentile(shares, [2.5, 97.5]) if shares.size else (np.nan, np.nan)
    return {
        "share": round(float(b.mean() - v.mean()) / gain, 4),
        "ci95": [round(float(lo), 4), round(float(hi), 4)],
    }


def gain_ci(default: np.ndarray, oracle: np.ndarray, repeats: int, seed: int) -> Gain:
    """The oracle's gain over default costs with the task resamples of share_ci."""
    d, o = (a.reshape(-1, repeats).mean(axis=1) for a in (default, oracle))
    idx = np.random.default_rng(seed).integers(d.size, size=(_BOOTSTRAP, d.size))
    gain = float(d.mean() - o.mean())
    return _gain(gain, d[idx].mean(axis=1) - o[idx].mean(axis=1), float(d.mean()))


def _gain(seconds: float, resampled: np.ndarray, trip: float) -> Gain:
    lo, hi = np.percentile(resampled, [2.5, 97.5])
    return {
        "seconds": round(seconds, 3),
        "ci95": [round(float(lo), 3), round(float(hi), 3)],
        "of_trip": round(seconds / trip, 5),
        "resolved": bool(lo > 0 and seconds >= NEGLIGIBLE_GAIN * trip),
    }


def saved_ci(default: np.ndarray, x: np.ndarray, repeats: int, seed: int) -> Saved:
    """Mean seconds per task that ``x`` saves against ``default`` (runs of a task together),
    with a 95% interval from the task resamples of share_ci."""
    d, v = (a.reshape(-1, repeats).mean(axis=1) for a in (default, x))
    idx = np.random.default_rng(seed).integers(d.size, size=(_BOOTSTRAP, d.size))
    return _saved(float(d.mean() - v.mean()), d[idx].mean(axis=1) - v[idx].mean(axis=1))


def _saved(seconds: float, resampled: np.ndarray) -> Saved:
    lo, hi = np.percentile(resampled, [2.5, 97.5])
    return {"seconds": round(seconds, 3), "ci95": [round(float(lo), 3), round(float(hi), 3)]}


def benefit_rows(times: dict[str, np.ndarray], repeats: int, seed: int) -> list[PlannerRow]:
    """Every planner's mean time, share and seconds saved against default costs, in ORDER."""
    return [
        {
            "planner": k,
            "mean_travel_s": round(float(times[k].mean()), 2),
            "share": share_ci(times["default"], times[k], times["oracle"], repeats, seed),
            "saved": saved_ci(times["default"], times[k], repeats, seed),
        }
        for k in ORDER
        if k in times
    ]


_ESTIMATOR = (
    "control variate: each run's travel time y minus beta x (c - E[c]), c = the run's route "
    "priced under the true model at the run's own speed and random obstacles (from its seed), "
    "E[c] = the same route at the expected speed and obstacles (exact), beta = the pooled "
    "within-planner regression slope of y on c - E[c], refitted in every bootstrap resample; "
    "unbiased for any fixed beta, since E[c - E[c]] = 0 run by run"
)


def adjusted_rows(
    times: dict[str, np.ndarray],
    controls: dict[str, tuple[np.ndarray, np.ndarray]],
    repeats: int,
    seed: int,
) -> tuple[list[PlannerRow], Adjustment, Gain]:
    """Every planner's regression-adjusted mean time, share and seconds saved (_ESTIMATOR), in ORDER, and the
    oracle's adjusted gain, with the task resamples of share_ci (so the plain and adjusted
    intervals compare)."""
    names = [k for k in ORDER if k in times and k in controls]
    y = np.stack([times[k] for k in names]).reshape(len(names), -1, repeats)
    d = np.stack([controls[k][0] - controls[k][1] for k in names]).reshape(y.shape)
    # per planner and task, sums over its runs: any resample of tasks is a sum of these
    sums = {
        "y": y.sum(axis=2),
        "d": d.sum(axis=2),
        "yd": (y * d).sum(axis=2),
        "dd": (d * d).sum(axis=2),
        "yy": (y * y).sum(axis=2),
    }
    n_tasks = y.shape[1]
    idx = np.random.default_rng(seed).integers(n_tasks, size=(_BOOTSTRAP, n_tasks))

    def estimate(pick: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(adjusted means (planners, B), beta (B,), correlation (B,)) over task resamples."""
        tot = {k: v[:, pick].sum(axis=-1) for k, v in sums.items()}  # (planners, B)
        runs = pick.shape[-1] * repeats
        cov = tot["yd"] - tot["y"] * tot["d"] / runs
        var_d = tot["dd"] - tot["d"] ** 2 / runs
        var_y = tot["yy"] - tot["y"] ** 2 / runs
        beta = cov.sum(axis=0) / np.maximum(var_d.sum(axis=0), 1e-12)
        corr = cov.sum(axis=0) / np.sqrt(np.maximum(var_d.sum(axis=0) * var_y.sum(axis=0), 1e-12))
        return (tot["y"] - beta * tot["d"]) / runs, beta, corr

    full, beta, corr = estimate(np.arange(n_tasks)[None, :])
    boot, _, _ = estimate(idx)
    col = {k: i for i, k in enumerate(names)}
    base, best = col["default"], col["oracle"]
    rows: list[PlannerRow] = []
    for k in names:
        m = full[:, 0]
        gain = float(m[base] - m[best])
        share: Share = {"share": None, "ci95": None}
        if gain > 0:
            ok = boot[base] - boot[best] > 0
            shares = (boot[base][ok] - boot[col[k]][ok]) / (boot[base][ok] - boot[best][ok])
            lo, hi = np.percentile(shares, [2.5, 97.5]) if shares.size else (np.nan, np.nan)
            share = {
                "share": round(float(m[base] - m[col[k]]) / gain, 4),
                "ci95": [round(float(lo), 4), round(float(hi), 4)],
            }
        rows.append(
            {
                "planner": k,
                "mean_travel_s": round(float(m[col[k]]), 2),
                "share": share,
                "saved": _saved(float(m[base] - m[col[k]]), boot[base] - boot[col[k]]),
            }
        )
    adjustment: Adjustment = {
        "estimator": _ESTIMATOR,
        "beta": round(float(beta[0]), 4),
        "correlation": round(float(corr[0]), 4),
    }
    trip = float(full[base, 0])
    return rows, adjustment, _gain(trip - float(full[best, 0]), boot[base] - boot[best], trip)
