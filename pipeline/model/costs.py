"""The cost lookup: per-arc regression trees exported as leaf rows, read without scikit-learn.

``models/costs.parquet`` (schema ``schemas/parquet/costs.json``) has one row per leaf: the arc,
the leaf's predicted weight, its events and deviance, and the conditions that lead to it, numeric
features as half-open intervals ``lo < x <= hi`` (the trees' ``x <= threshold`` goes left) and
categorical features as sets. ``models/costs.json`` holds the same rows in a compact JSON form
for readers without Parquet; :meth:`CostLookup.load` reads either.

An arc with too few events for a tree of its own gets the leaves of its group's tree (level
``corridor``: arcs of its type and corridor; ``type``; ``global``: all arcs), scaled by its own
factor shrunk toward the group's typical arc (``sitcost train --prior pooled``, the default); ``--prior flat`` keeps the
paper's default weight 1.0 for them. Every leaf carries its spread (``std``) and the standard
error of its weight (``se``); :class:`CostResult` says which level answered each arc. The
training settings travel with the lookup (:class:`TrainingSettings`, Parquet schema metadata and
the JSON form's ``training``), so readers use what training used.

A query matches the situation against every leaf at once (NumPy arrays over all leaves), so all
arcs of a map cost a few dozen array operations, not one tree walk per arc. Fallbacks, reported
per arc in :class:`CostResult`:

- an arc without any row (flat prior, or unknown to the training world): the default weight 1.0;
- a numeric feature outside the arc's training range: clamped to the range. Split thresholds lie
  strictly inside the training range, so the clamped value reaches the leaf the tree itself
  would; the report says the prediction is an extrapolation;
- a category the arc never saw (or ``None``, unspecified): the feature is ignored for that arc,
  and the weight is the sample-weighted mean of the leaves that the other features reach, i.e.
  the expectation over the categories seen in training.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core import tables
from pipeline.core.atomic import replacing, write_atomic
from pipeline.core.errors import LookupFileError, SchemaError
from pipeline.model.settings import PRIORS as PRIORS
from pipeline.model.settings import TrainingSettings as TrainingSettings

if TYPE_CHECKING:
    from pipeline.core.store import Store

NUMERIC = ("ct_s", "speed_cm_s", "year", "month", "date")
CATEGORICAL = ("day_of_week", "prior_arc", "goal")
FEATURES = ("ct_s", "day_of_week", "speed_cm_s", "prior_arc", "goal", "year", "month", "date")
DEFAULT_WEIGHT = 1.0
JSON_FORMAT = "sitcost-costs/1"
LEVELS = ("arc", "corridor", "type", "global")  # most specific first
_META_KEY = b"sitcost.training"


def leaf_schema() -> pa.Schema:
    """The declared Arrow schema of the leaf table (``schemas/parquet/costs.json``)."""
    return tables.schema("costs")


Category = int | str


@dataclass(frozen=True)
class Situation:
    """The situation a plan is made in; ``None`` for prior_arc/goal means not known."""

    when: datetime
    speed_cm_s: float
    prior_arc: int | None = None
    goal: str | None = None

    def numeric(self) -> np.ndarray:
        """Values of NUMERIC as float32 (as the trees compare them), widened to float64."""
        t = self.when
        ct_s = t.hour * 3600 + t.minute * 60 + t.second
        vals = (ct_s, self.speed_cm_s, t.year, t.month, t.day)
        return np.asarray(vals, dtype=np.float32).astype(np.float64)

    def category(self, name: str) -> Category | None:
        """The value of a categorical feature (day_of_week 0 = Sunday, as the events table)."""
        if name == "day_of_week":
            return (self.when.weekday() + 1) % 7
        if name == "prior_arc":
            return self.prior_arc
        return self.goal


@dataclass(frozen=True)
class CostResult:
    """Weights of the asked arcs and, per arc that needed one, the fallbacks applied."""

    weights: dict[int, float]
    no_tree: tuple[int, ...] = ()
    fallbacks: dict[int, tuple[str, ...]] = field(default_factory=dict)
    se: dict[int, float] = field(default_factory=dict)  # standard error of each weight (0: none)
    levels: dict[int, str] = field(default_factory=dict)  # LEVELS, or "default" (no row)


# ------------------------------------------------------------------------------------ writing
def leaf_table(df: pl.DataFrame, origin: str = "<leaf table>") -> pa.Table:
    """The leaf rows as an Arrow table of the declared schema; LookupFileError if they are not."""
    try:
        return tables.conform("costs", df)
    except SchemaError as exc:
        raise LookupFileError(f"{origin}: {exc}") from exc


def write_lookup(
    table: pa.Table,
    parquet: Path,
    json_path: Path | None = None,
    settings: TrainingSettings | None = None,
) -> None:
    """Write the leaf table atomically as Parquet (and, if given, its compact JSON form).

    ``settings``: how it was trained, stored in the Parquet schema metadata and the JSON form.
    """
    if not table.schema.equals(leaf_schema()):
        raise LookupFileError(f"{parquet}: leaf table schema differs from the declared costs")
    meta = {} if settings is None else {_META_KEY: orjson.dumps(settings.to_json())}
    with replacing(parquet) as tmp:
        pq.write_table(table.replace_schema_metadata(meta), tmp, compression="zstd")
    if json_path is not None:
        doc: dict[str, Any] = {
            "format": JSON_FORMAT,
            "columns": table.schema.names,
            "rows": [list(r.values()) for r in table.to_pylist()],
        }
        if settings is not None:
            doc["training"] = settings.to_json()
        write_atomic(json_path, orjson.dumps(doc) + b"\n")


# ------------------------------------------------------------------------------------ reading
def _read_table(path: Path) -> tuple[pa.Table, TrainingSettings | None]:
    if not path.is_file():
        raise LookupFileError(f"{path}: cost lookup file not found")
    if path.suffix == ".json":
        return _read_json(path)
    return _read_parquet(path, str(path))


def _read_parquet(
    source: Path | pa.BufferReader, path: str
) -> tuple[pa.Table, TrainingSettings | None]:
    try:
        got = pq.read_table(source)
    except (OSError, pa.ArrowInvalid) as exc:
        raise LookupFileError(f"{path}: not a readable Parquet cost lookup ({exc})") from exc
    if not got.schema.equals(leaf_schema()):
        raise LookupFileError(f"{path}: schema differs from the declared costs leaf table")
    raw = (got.schema.metadata or {}).get(_META_KEY)
    if raw is None:
        return got, None
    try:
        doc = orjson.loads(raw)
    except orjson.JSONDecodeError as exc:
        raise LookupFileError(f"{path}: training settings are not valid JSON ({exc})") from exc
    return got, TrainingSettings.from_json(doc, str(path))


def _read_json(path: Path) -> tuple[pa.Table, TrainingSettings | None]:
    try:
        doc = orjson.loads(path.read_bytes())
    except orjson.JSONDecodeError as exc:
        raise LookupFileError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != JSON_FORMAT:
        raise LookupFileError(f"{path}: not a {JSON_FORMAT} cost lookup")
    names = leaf_schema().names
    if doc.get("columns") != names:
        raise LookupFileError(f"{path}: columns differ from the declared costs leaf table")
    rows = doc.get("rows")
    if not isinstance(rows, list) or any(
        not isinstance(r, list) or len(r) != len(names) for r in rows
    ):
        raise LookupFileError(f"{path}: rows must be lists of {len(names)} values")
    cols = list(zip(*rows, strict=True)) if rows else [() for _ in names]
    settings = None
    if "training" in doc:
        settings = TrainingSettings.from_json(doc["training"], str(path))
    try:
        table = pa.table(
            {
                n: pa.array(list(c), type=leaf_schema().field(n).type)
                for n, c in zip(names, cols, strict=True)
            }
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise LookupFileError(f"{path}: values do not fit the declared types ({exc})") from exc
    return table, settings


@dataclass(frozen=True)
class _Categorical:
    """One categorical feature over all leaves: a vocabulary and per-leaf membership."""

    vocab: dict[Category, int]
    member: (
        np.ndarray
    )  # (n_leaves, V) bool: the leaf holds the category (all True if unconstrained)
    unseen_leaf: np.ndarray  # (n_leaves, V) bool: the leaf's arc constrains f and never saw it
    constrains: np.ndarray  # (n_trees,) bool: some leaf of the arc constrains f
    unseen_arc: np.ndarray  # (n_trees, V) bool


class CostLookup:
    """The leaf table as arrays; :meth:`weights` answers one situation for all arcs at once."""

    def __init__(
        self,
        table: pa.Table,
        origin: str = "<cost lookup>",
        settings: TrainingSettings | None = None,
    ) -> None:
        self.origin = origin
        self.settings = settings  # None: a lookup written without its training settings
        df = pl.from_arrow(table)
        assert isinstance(df, pl.DataFrame)
        self.table = df.sort("arc", "leaf")
        _check_rows(self.table, origin)
        arc_col = self.table["arc"].to_numpy()
        self.arcs, self.arc_of_leaf = np.unique(arc_col, return_inverse=True)
        self.arc_index = {int(a): i for i, a in enumerate(self.arcs)}
        self.value = self.table["weight"].to_numpy().astype(np.float64)
        self.sample_weight = self.table["sample_weight"].to_numpy().astype(np.float64)
        self.se = self.table["se"].to_numpy().astype(np.float64)
        self.lo = np.stack([_bound(self.table, f"{f}_lo", -np.inf) for f in NUMERIC])
        self.hi = np.stack([_bound(self.table, f"{f}_hi", np.inf) for f in NUMERIC])
        first = np.searchsorted(arc_col, self.arcs)  # the first leaf row of every arc
        self.arc_level = self.table["level"].to_numpy()[first]
        self.rmin = np.stack([self.table[f"{f}_min"].to_numpy()[first] for f in NUMERIC])
        self.rmax = np.stack([self.table[f"{f}_max"].to_numpy()[first] for f in NUMERIC])
        self.cats = {f: self._categorical(f) for f in CATEGORICAL}

    @classmethod
    def load(cls, path: str | Path) -> CostLookup:
        """Read a lookup (``.parquet`` or its ``.json`` form); LookupFileError on any fault."""
        p = Path(path)
        table, settings = _read_table(p)
        return cls(table, str(p), settings)

    @classmethod
    def load_store(cls, store: Store, name: str = "models/costs.parquet") -> CostLookup:
        """Read the Parquet lookup object ``name`` of an object-store root (one GET: it is
        small); LookupFileError on any fault, naming its URL."""
        url = store.url_of(name)
        try:
            data = store.read_bytes(name)
        except FileNotFoundError:
            raise LookupFileError(f"{url}: cost lookup file not found") from None
        table, settings = _read_parquet(pa.BufferReader(data), url)
        return cls(table, url, settings)

    def _categorical(self, name: str) -> _Categorical:
        sets = self.table[name].to_list()
        vocab: dict[Category, int] = {}
        for s in sets:
            for c in s or ():
                vocab.setdefault(c, len(vocab))
        n, v = len(sets), len(vocab)
        constrained = np.array([s is not None for s in sets], dtype=bool)
        member = np.ones((n, v), dtype=bool)
        for i, s in enumerate(sets):
            if s is not None:
                member[i] = False
                member[i, [vocab[c] for c in s]] = True
        seen_arc = np.zeros((self.arcs.size, v), dtype=bool)
        np.logical_or.at(seen_arc, self.arc_of_leaf[constrained], member[constrained])
        constrains = np.bincount(self.arc_of_leaf[constrained], minlength=self.arcs.size) > 0
        unseen_arc = constrains[:, None] & ~seen_arc
        return _Categorical(vocab, member, unseen_arc[self.arc_of_leaf], constrains, unseen_arc)

    def tree_arcs(self) -> list[int]:
        """Arcs that have a tree of their own (level ``arc``), ascending."""
        return [int(a) for a, lv in zip(self.arcs, self.arc_level, strict=True) if lv == "arc"]

    def row_arcs(self) -> list[int]:
        """Arcs with rows at any level (own tree or a group's), ascending."""
        return [int(a) for a in self.arcs]

    def level_of(self) -> dict[int, str]:
        """The level that answers for every arc with rows."""
        return {int(a): str(lv) for a, lv in zip(self.arcs, self.arc_level, strict=True)}

    def weight_array(self, situation: Situation) -> tuple[np.ndarray, np.ndarray]:
        """(weights, fallback flags) of every arc with rows, aligned with ``self.arcs``.

        Flags: bit 0..4 = NUMERIC feature out of range, bit 5..7 = CATEGORICAL feature ignored.
        """
        w, flags, _ = self.weight_se_array(situation)
        return w, flags

    def weight_se_array(self, situation: Situation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(weights, fallback flags, standard errors) of every arc with rows (``self.arcs``)."""
        x = situation.numeric()
        flags = ((x[:, None] < self.rmin) | (x[:, None] > self.rmax)).astype(np.int64)
        flags = (flags << np.arange(len(NUMERIC))[:, None]).sum(axis=0)
        xl = np.clip(x[:, None], self.rmin, self.rmax)[:, self.arc_of_leaf]
        mask = ((self.lo < xl) & (xl <= self.hi)).all(axis=0)
        for k, name in enumerate(CATEGORICAL):
            cat = self.cats[name]
            j = cat.vocab.get(situation.category(name))  # type: ignore[arg-type]
            if j is None:  # unknown to every arc: ignore it wherever an arc splits on it
                flags |= cat.constrains.astype(np.int64) << (len(NUMERIC) + k)
                continue
            mask &= cat.member[:, j] | cat.unseen_leaf[:, j]
            flags |= cat.unseen_arc[:, j].astype(np.int64) << (len(NUMERIC) + k)
        return self._leaf_means(mask, self.value), flags, self._leaf_means(mask, self.se)

    def _leaf_means(self, mask: np.ndarray, value: np.ndarray) -> np.ndarray:
        """Per arc: the matched leaf's value, or the sample-weighted mean of several."""
        idx = self.arc_of_leaf[mask]
        m = self.arcs.size
        count = np.bincount(idx, minlength=m)
        single = np.bincount(idx, weights=value[mask], minlength=m)
        num = np.bincount(idx, weights=(value * self.sample_weight)[mask], minlength=m)
        den = np.bincount(idx, weights=self.sample_weight[mask], minlength=m)
        with np.errstate(invalid="ignore", divide="ignore"):
            many = num / den
        return np.where(count == 1, single, np.where(count == 0, np.nan, many))

    def weights(self, situation: Situation, arcs: list[int] | None = None) -> CostResult:
        """The weight of every arc in ``arcs`` (default: the arcs with rows) for a situation."""
        w, flags, se = self.weight_se_array(situation)
        tree_w = dict(zip(self.arcs.tolist(), w.tolist(), strict=True))
        tree_se = dict(zip(self.arcs.tolist(), se.tolist(), strict=True))
        level = self.level_of()
        fallbacks: dict[int, tuple[str, ...]] = {}
        for i in np.flatnonzero(flags | np.isnan(w)):
            arc = int(self.arcs[i])
            fallbacks[arc] = self._reasons(arc, int(i), int(flags[i]), situation)
            if np.isnan(w[i]):  # no leaf holds the situation: only a malformed table does that
                tree_w[arc], tree_se[arc] = DEFAULT_WEIGHT, 0.0
        if arcs is None:
            return CostResult(tree_w, (), fallbacks, tree_se, level)
        out: dict[int, float] = {}
        out_se: dict[int, float] = {}
        out_level: dict[int, str] = {}
        no_tree: list[int] = []
        for a in arcs:
            got = tree_w.get(a)
            if got is None:
                no_tree.append(a)
                got = DEFAULT_WEIGHT
            out[a] = got
            out_se[a] = tree_se.get(a, 0.0)
            out_level[a] = level.get(a, "default")
        return CostResult(
            out,
            tuple(no_tree),
            {a: r for a, r in fallbacks.items() if a in out},
            out_se,
            out_level,
        )

    def _reasons(self, arc: int, i: int, flags: int, s: Situation) -> tuple[str, ...]:
        x = s.numeric()
        out = []
        for k, name in enumerate(NUMERIC):
            if flags >> k & 1:
                out.append(
                    f"{name} {x[k]:g} outside the training range "
                    f"[{self.rmin[k, i]:g}, {self.rmax[k, i]:g}]: clamped"
                )
        for k, name in enumerate(CATEGORICAL):
            if flags >> (len(NUMERIC) + k) & 1:
                value = s.category(name)
                what = "unspecified" if value is None else f"{value!r} unseen"
                out.append(f"{name} {what}: averaged over the leaves of its categories")
        if not out:
            out.append("no leaf holds the situation: default weight 1.0")
        return tuple(out)


def _bound(df: pl.DataFrame, col: str, default: float) -> np.ndarray:
    return df[col].fill_null(default).to_numpy().astype(np.float64)


def _check_rows(df: pl.DataFrame, origin: str) -> None:
    """Content checks that the schema cannot express; LookupFileError naming the fault."""
    if df.is_empty():
        return
    if df.select(pl.struct("arc", "leaf").is_duplicated().any()).item():
        raise LookupFileError(f"{origin}: duplicate (arc, leaf) rows")
    w = df["weight"].to_numpy()
    if not np.all(np.isfinite(w) & (w > 0)):
        raise LookupFileError(f"{origin}: leaf weights must be finite and positive")
    if not np.all(df["sample_weight"].to_numpy() > 0):
        raise LookupFileError(f"{origin}: leaf sample weights must be positive")
    se = df["se"].to_numpy()
    if not np.all(np.isfinite(se) & (se >= 0)):
        raise LookupFileError(f"{origin}: leaf standard errors must be finite and >= 0")
    if not set(df["level"].to_list()) <= set(LEVELS):
        raise LookupFileError(f"{origin}: leaf levels must be one of {', '.join(LEVELS)}")
    if df.group_by("arc").agg(pl.col("level").n_unique()).get_column("level").max() != 1:
        raise LookupFileError(f"{origin}: an arc's leaves must all be of one level")
    for f in NUMERIC:
        lo, hi = _bound(df, f"{f}_lo", -np.inf), _bound(df, f"{f}_hi", np.inf)
        if not np.all(lo < hi):
            raise LookupFileError(f"{origin}: empty {f} interval in some leaf")
        rmin, rmax = df[f"{f}_min"].to_numpy(), df[f"{f}_max"].to_numpy()
        if not np.all(np.isfinite(rmin) & np.isfinite(rmax) & (rmin <= rmax)):
            raise LookupFileError(f"{origin}: bad {f} training range in some leaf")
    for f in CATEGORICAL:
        if any(s is not None and len(s) == 0 for s in df[f].to_list()):
            raise LookupFileError(f"{origin}: empty {f} set in some leaf")


def situation_row(s: Situation) -> dict[str, Any]:
    """The situation as one row of the training features (FEATURES order)."""
    x = s.numeric()
    num = dict(zip(NUMERIC, x.tolist(), strict=True))
    return {f: num[f] if f in num else s.category(f) for f in FEATURES}
