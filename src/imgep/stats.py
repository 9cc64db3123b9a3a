"""Statistical tests on final coverage between pairs of algorithms, over seeds (the paper's significance tests).

For each pair (A, B) of algorithms we compare the final coverage of their runs, one value per seed, with Welch's
two-sample t-test. Welch rather than Student because the algorithms differ in how much they vary across seeds
(random parameter exploration is nearly constant, goal exploration in a learned space much less so), and Student's
pooled-variance test is miscalibrated when the variances and the group sizes differ. Beside the t statistic, its
Welch–Satterthwaite degrees of freedom and the two-sided p-value, each row carries an effect size (Hedges' g) and a
percentile-bootstrap confidence interval of the difference of means, so a reader sees how large a difference is, not
only whether it is significant.

Rows are plain dicts of Python scalars (JSON-able) with the keys of ``COLUMNS``; ``write_tables`` stores them as a
full-precision CSV and a readable Markdown table.
"""

from __future__ import annotations

import csv
import io
import math
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats as sps

from imgep.fileio import atomic_write

COLUMNS = (
    "a",
    "b",
    "n_a",
    "n_b",
    "mean_a",
    "std_a",
    "mean_b",
    "std_b",
    "difference",
    "t",
    "df",
    "p",
    "hedges_g",
    "ci_low",
    "ci_high",
    "n_boot",
    "confidence",
)
_STR_COLUMNS = frozenset({"a", "b"})
_INT_COLUMNS = frozenset({"n_a", "n_b", "n_boot"})


def _as_group(x, name: str) -> np.ndarray:
    """Check one group's values, shape (n,), and return them as float64."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array of values per seed, got shape {x.shape}")
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise ValueError(f"{name}: {bad.size} non-finite value(s), first at index {bad[0]} ({x[bad[0]]})")
    if x.size < 2:
        raise ValueError(f"{name}: need at least 2 finite values, got {x.size}")
    return x


def _mean_var(x: np.ndarray) -> tuple[float, float]:
    """Mean and sample variance (ddof=1) of ``x`` (n,); exactly (x[0], 0) for a constant group."""
    # Summing equal floats can be off by an ulp, which would turn "no variance" into a tiny one and identical
    # constant groups into "different" ones.
    if np.all(x == x[0]):
        return float(x[0]), 0.0
    return float(x.mean()), float(x.var(ddof=1))


def _welch(mean_a: float, var_a: float, n_a: int, mean_b: float, var_b: float, n_b: int) -> tuple[float, float, float]:
    """Welch's t, its Welch–Satterthwaite degrees of freedom and the two-sided p-value.

    With no variance in either group the test is degenerate: df is undefined (nan); t and p are nan when the means
    are equal, and t = ±inf, p = 0 when they differ (the groups are two distinct constants).
    """
    se2_a, se2_b = var_a / n_a, var_b / n_b
    se2 = se2_a + se2_b
    diff = mean_a - mean_b
    if se2 == 0:
        if diff == 0:
            return math.nan, math.nan, math.nan
        return math.copysign(math.inf, diff), math.nan, 0.0
    t = diff / math.sqrt(se2)
    df = se2**2 / (se2_a**2 / (n_a - 1) + se2_b**2 / (n_b - 1))
    p = float(2 * sps.t.sf(abs(t), df))
    return t, df, p


def _hedges_g(mean_a: float, var_a: float, n_a: int, mean_b: float, var_b: float, n_b: int) -> float:
    """Cohen's d with the pooled sample SD, times J = 1 - 3 / (4 (n_a + n_b) - 9).

    nan when both groups are constant with equal means, ±inf when they are distinct constants.
    """
    diff = mean_a - mean_b
    pooled = math.sqrt(((n_a - 1) * var_a + (n_b - 1) * var_b) / (n_a + n_b - 2))
    j = 1 - 3 / (4 * (n_a + n_b) - 9)
    if pooled == 0:
        return math.nan if diff == 0 else math.copysign(math.inf, diff)
    return j * diff / pooled


def bootstrap_ci(
    a: np.ndarray, b: np.ndarray, *, n_boot: int, confidence: float, rng: np.random.Generator
) -> tuple[float, float]:
    """Percentile bootstrap CI of mean(a) - mean(b), a (n_a,), b (n_b,), each group resampled independently."""
    # Means of resamples taken relative to the first value, so a constant group resamples to exactly its value.
    boot_a = a[0] + (a - a[0])[rng.integers(0, a.size, (n_boot, a.size))].mean(axis=1)  # (n_boot,)
    boot_b = b[0] + (b - b[0])[rng.integers(0, b.size, (n_boot, b.size))].mean(axis=1)
    alpha = 1 - confidence
    low, high = np.quantile(boot_a - boot_b, [alpha / 2, 1 - alpha / 2])
    return float(low), float(high)


def welch_test(
    a,
    b,
    *,
    name_a: str,
    name_b: str,
    n_boot: int = 10000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict:
    """Welch's t-test of a (n_a,) against b (n_b,), final coverage per seed, as one row with the keys of ``COLUMNS``.

    The bootstrap draws come from ``np.random.default_rng(seed)`` only. See ``_welch`` and ``_hedges_g`` for the
    degenerate case of two constant groups (nan or infinite t and g, nan df).
    """
    if isinstance(n_boot, bool) or not isinstance(n_boot, int | np.integer) or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    a, b = _as_group(a, name_a), _as_group(b, name_b)
    (mean_a, var_a), (mean_b, var_b) = _mean_var(a), _mean_var(b)
    n_a, n_b = a.size, b.size
    t, df, p = _welch(mean_a, var_a, n_a, mean_b, var_b, n_b)
    ci_low, ci_high = bootstrap_ci(a, b, n_boot=int(n_boot), confidence=confidence, rng=np.random.default_rng(seed))
    return {
        "a": str(name_a),
        "b": str(name_b),
        "n_a": int(n_a),
        "n_b": int(n_b),
        "mean_a": mean_a,
        "std_a": math.sqrt(var_a),
        "mean_b": mean_b,
        "std_b": math.sqrt(var_b),
        "difference": mean_a - mean_b,
        "t": float(t),
        "df": float(df),
        "p": float(p),
        "hedges_g": float(_hedges_g(mean_a, var_a, n_a, mean_b, var_b, n_b)),
        "ci_low": ci_low,
        "ci_high": ci_high,
        "n_boot": int(n_boot),
        "confidence": float(confidence),
    }


def pair_seed(seed: int, name_a: str, name_b: str) -> int:
    """The bootstrap seed of the pair (name_a, name_b): a function of ``seed`` and the two names only.

    Uses CRC-32 of the UTF-8 names (stable across processes, unlike ``hash()``), so a pair's CI does not change when
    other pairs are added, removed or reordered. (A, B) and (B, A) get different streams.
    """
    key = [zlib.crc32(name_a.encode()), zlib.crc32(name_b.encode())]
    return int(np.random.SeedSequence([seed, *key]).generate_state(1, np.uint64)[0])


def pairwise_tests(
    final: dict[str, np.ndarray],
    pairs: Sequence[tuple[str, str]],
    *,
    n_boot: int = 10000,
    confidence: float = 0.95,
    seed: int = 0,
) -> list[dict]:
    """One ``welch_test`` per pair, in the order given; ``final`` maps algorithm name -> final coverage (n_seeds,).

    Pair (A, B) is tested with ``seed=pair_seed(seed, A, B)``, so its row depends only on ``seed``, A and B.
    """
    for pair in pairs:
        for name in pair:
            if name not in final:
                raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(map(repr, final)) or 'none'}")
    return [
        welch_test(
            final[name_a],
            final[name_b],
            name_a=name_a,
            name_b=name_b,
            n_boot=n_boot,
            confidence=confidence,
            seed=pair_seed(seed, name_a, name_b),
        )
        for name_a, name_b in pairs
    ]


def _format_p(p: float) -> str:
    if math.isnan(p):
        return "nan"
    if p == 0:
        return "0"
    return f"{p:.1e}" if p < 1e-3 else f"{p:.3f}"


def _cell(text: str) -> str:
    return str(text).replace("|", r"\|")


def format_markdown(rows: list[dict]) -> str:
    """A GitHub pipe table of the rows: one header, one separator and one line per row, ending in a newline."""
    levels = {row["confidence"] for row in rows}
    ci_header = f"{levels.pop():.0%} CI" if len(levels) == 1 else "CI"
    header = ["A", "B", "n (A / B)", "A mean ± sd", "B mean ± sd", "A − B", "t", "df", "p", "Hedges' g", ci_header]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(header) - 2)) + "|"]
    for row in rows:
        ci = f"[{row['ci_low']:.3f}, {row['ci_high']:.3f}]"
        if ci_header == "CI":
            ci = f"{row['confidence']:.0%}: {ci}"
        cells = [
            _cell(row["a"]),
            _cell(row["b"]),
            f"{row['n_a']} / {row['n_b']}",
            f"{row['mean_a']:.3f} ± {row['std_a']:.3f}",
            f"{row['mean_b']:.3f} ± {row['std_b']:.3f}",
            f"{row['difference']:.3f}",
            f"{row['t']:.2f}",
            f"{row['df']:.1f}",
            _format_p(row["p"]),
            f"{row['hedges_g']:.2f}",
            ci,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _csv_bytes(rows: list[dict]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        # Python's str(float) is the shortest repr that round-trips, so the CSV keeps full precision.
        writer.writerow([row[c] for c in COLUMNS])
    return buf.getvalue().encode("utf-8")


def write_tables(rows: list[dict], csv_path, md_path) -> None:
    """Write the rows as a CSV with every column of ``COLUMNS`` and as a Markdown table, each file atomically."""
    data, text = _csv_bytes(rows), format_markdown(rows).encode("utf-8")
    for path, content in ((Path(csv_path), data), (Path(md_path), text)):
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda f, content=content: f.write(content))


def read_table(csv_path) -> list[dict]:
    """Read a CSV written by ``write_tables``: names as str, counts as int, the rest as float."""
    with open(csv_path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = tuple(next(reader, ()))
        if header != COLUMNS:
            raise ValueError(f"{csv_path}: expected columns {', '.join(COLUMNS)}; got {', '.join(header) or 'none'}")
        rows = []
        for line in reader:
            if len(line) != len(COLUMNS):
                raise ValueError(f"{csv_path}: line {reader.line_num} has {len(line)} fields, expected {len(COLUMNS)}")
            rows.append({c: _parse(c, v) for c, v in zip(COLUMNS, line, strict=True)})
    return rows


def _parse(column: str, value: str) -> str | int | float:
    if column in _STR_COLUMNS:
        return value
    return int(value) if column in _INT_COLUMNS else float(value)
