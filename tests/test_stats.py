import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats as sps

from imgep.stats import COLUMNS, format_markdown, pair_seed, pairwise_tests, read_table, welch_test, write_tables

N_BOOT = 2000


def run(a, b, **kwargs) -> dict:
    kwargs.setdefault("n_boot", N_BOOT)
    return welch_test(a, b, name_a="A", name_b="B", **kwargs)


def same(x, y) -> bool:
    """Equal, with nan equal to nan."""
    return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))


SAMPLES = {
    "equal n": ([0.61, 0.58, 0.66, 0.63, 0.59], [0.41, 0.52, 0.35, 0.47, 0.44]),
    "unequal n": ([0.3, 0.31, 0.29, 0.33], [0.2, 0.45, 0.1, 0.38, 0.27, 0.5, 0.15]),
    "n = 2 and 9": ([1.0, 3.5], [2.0, 2.1, 1.9, 2.4, 2.2, 1.7, 2.05, 2.3, 2.6]),
    "b larger, one group constant": ([0.2, 0.2, 0.2], [0.25, 0.4, 0.3, 0.22]),
    "large difference": ([0.9, 0.91, 0.92, 0.905, 0.915], [0.1, 0.11, 0.12, 0.105, 0.1]),
}


@pytest.mark.filterwarnings("ignore:Precision loss:RuntimeWarning")  # scipy, on the constant group
@pytest.mark.parametrize("a, b", SAMPLES.values(), ids=SAMPLES.keys())
def test_t_df_p_match_scipy_welch(a, b):
    row = run(a, b)
    ref = sps.ttest_ind(a, b, equal_var=False)
    assert row["t"] == pytest.approx(ref.statistic, rel=1e-12)
    assert row["df"] == pytest.approx(ref.df, rel=1e-12)
    assert row["p"] == pytest.approx(ref.pvalue, rel=1e-9)
    assert (row["n_a"], row["n_b"]) == (len(a), len(b))
    assert row["mean_a"] == pytest.approx(np.mean(a)) and row["std_b"] == pytest.approx(np.std(b, ddof=1))
    assert row["difference"] == pytest.approx(np.mean(a) - np.mean(b))


def test_row_has_the_columns_and_is_json_able():
    row = run(*SAMPLES["unequal n"])
    assert tuple(row) == COLUMNS
    assert json.loads(json.dumps(row, allow_nan=False)) == row
    assert all(type(row[c]) is float for c in COLUMNS if c not in {"a", "b", "n_a", "n_b", "n_boot"})
    assert (type(row["n_a"]), type(row["n_boot"]), row["a"], row["b"]) == (int, int, "A", "B")


def test_hedges_g_worked_by_hand():
    # a = [1, 2, 3]: mean 2, sample variance ((-1)^2 + 0 + 1^2) / 2 = 1
    # b = [2, 4]:    mean 3, sample variance ((-1)^2 + 1^2) / 1 = 2
    # pooled variance = (2 * 1 + 1 * 2) / (3 + 2 - 2) = 4/3, so d = (2 - 3) / sqrt(4/3) = -sqrt(3)/2
    # J = 1 - 3 / (4 * 5 - 9) = 8/11, so g = -sqrt(3)/2 * 8/11 = -4 sqrt(3) / 11 = -0.62984...
    row = run([1.0, 2.0, 3.0], [2.0, 4.0])
    assert row["hedges_g"] == pytest.approx(-4 * math.sqrt(3) / 11, rel=1e-12)
    assert welch_test([2.0, 4.0], [1.0, 2.0, 3.0], name_a="B", name_b="A", n_boot=10)["hedges_g"] == pytest.approx(
        4 * math.sqrt(3) / 11
    )


def test_bootstrap_is_deterministic_per_seed_and_ignores_global_state():
    a, b = SAMPLES["unequal n"]
    # the legacy global stream is checked on purpose: it must be neither used nor moved
    state = np.random.get_state()  # noqa: NPY002
    first = run(a, b, seed=3)
    assert run(a, b, seed=3) == first
    other = run(a, b, seed=4)
    after = np.random.get_state()  # noqa: NPY002
    assert state[2:] == after[2:] and np.array_equal(state[1], after[1])
    assert (other["ci_low"], other["ci_high"]) != (first["ci_low"], first["ci_high"])
    assert {k: v for k, v in other.items() if not k.startswith("ci_")} == {
        k: v for k, v in first.items() if not k.startswith("ci_")
    }


def test_bootstrap_ci_contains_the_difference_and_matches_normal_theory(rng):
    a, b = rng.normal(0.6, 0.05, 400), rng.normal(0.5, 0.1, 300)
    row = run(a, b, seed=1)
    assert row["ci_low"] < row["difference"] < row["ci_high"]
    assert row["ci_low"] > 0  # the groups really differ
    # For large n the percentile bootstrap approaches difference ± z * standard error (with the 1/n variances).
    se = math.sqrt(a.var() / a.size + b.var() / b.size)
    z = sps.norm.ppf(0.975)
    assert row["ci_low"] == pytest.approx(row["difference"] - z * se, abs=0.15 * z * se)
    assert row["ci_high"] == pytest.approx(row["difference"] + z * se, abs=0.15 * z * se)
    narrow = run(a, b, seed=1, confidence=0.5)
    assert row["ci_low"] < narrow["ci_low"] < narrow["ci_high"] < row["ci_high"]


def test_bootstrap_ci_narrows_as_n_grows(rng):
    widths = []
    for n in (5, 40, 320):
        row = run(rng.normal(0.6, 0.1, n), rng.normal(0.5, 0.1, n), seed=0)
        assert row["ci_low"] <= row["difference"] <= row["ci_high"]
        widths.append(row["ci_high"] - row["ci_low"])
    assert widths[0] > 2 * widths[1] > 4 * widths[2]  # about 1 / sqrt(n): a factor sqrt(8) per step


def test_identical_constant_groups_give_nan_not_an_error():
    row = run([0.1, 0.1, 0.1], [0.1] * 5)  # 0.1 is inexact: the mean must not drift by an ulp
    assert math.isnan(row["t"]) and math.isnan(row["p"]) and math.isnan(row["hedges_g"]) and math.isnan(row["df"])
    assert (row["difference"], row["std_a"], row["std_b"]) == (0.0, 0.0, 0.0)
    assert (row["ci_low"], row["ci_high"]) == (0.0, 0.0)


def test_distinct_constant_groups_are_infinitely_separated():
    row = run([0.2, 0.2, 0.2], [0.5, 0.5])
    assert row["t"] == -math.inf and row["hedges_g"] == -math.inf and row["p"] == 0.0
    assert math.isnan(row["df"])
    assert row["ci_low"] == row["ci_high"] == pytest.approx(-0.3)


@pytest.mark.parametrize(
    "a, message",
    [
        ([0.5], "RGE-VAE: need at least 2 finite values, got 1"),
        ([], "RGE-VAE: need at least 2 finite values, got 0"),
        ([0.5, np.nan, 0.4], "RGE-VAE: 1 non-finite value"),
        ([0.5, np.inf], "RGE-VAE: 1 non-finite value"),
        ([[0.5, 0.4], [0.3, 0.2]], r"RGE-VAE: expected a 1-D array .* shape \(2, 2\)"),
    ],
)
def test_bad_groups_raise_naming_the_group(a, message):
    with pytest.raises(ValueError, match=message):
        welch_test(a, [0.1, 0.2, 0.3], name_a="RGE-VAE", name_b="RPE", n_boot=10)
    with pytest.raises(ValueError, match=message):
        welch_test([0.1, 0.2, 0.3], a, name_a="RPE", name_b="RGE-VAE", n_boot=10)


@pytest.mark.parametrize("kwargs", [{"n_boot": 0}, {"n_boot": 2.5}, {"confidence": 1.0}, {"confidence": 0.0}])
def test_bad_settings_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        run([0.1, 0.2], [0.3, 0.4], **kwargs)


FINAL = {
    "RPE": np.array([0.1, 0.12, 0.11, 0.105]),
    "RGE-VAE": np.array([0.4, 0.5, 0.45, 0.38, 0.52]),
    "RGE-EFR": np.array([0.6, 0.55, 0.62, 0.58]),
}
PAIRS = [("RGE-VAE", "RPE"), ("RGE-EFR", "RPE"), ("RGE-EFR", "RGE-VAE")]


def test_pairwise_rows_do_not_depend_on_the_other_pairs():
    rows = pairwise_tests(FINAL, PAIRS, n_boot=N_BOOT, seed=7)
    assert [(r["a"], r["b"]) for r in rows] == PAIRS
    reordered = pairwise_tests(FINAL, PAIRS[::-1], n_boot=N_BOOT, seed=7)
    assert reordered[::-1] == rows
    assert pairwise_tests(FINAL, PAIRS[1:2], n_boot=N_BOOT, seed=7) == rows[1:2]
    for row, (name_a, name_b) in zip(rows, PAIRS, strict=True):
        direct = welch_test(
            FINAL[name_a], FINAL[name_b], name_a=name_a, name_b=name_b, n_boot=N_BOOT, seed=pair_seed(7, name_a, name_b)
        )
        assert row == direct
    # each pair has its own stream, and the stream depends on the seed
    assert len({pair_seed(7, *pair) for pair in PAIRS}) == len(PAIRS)
    other = pairwise_tests(FINAL, PAIRS, n_boot=N_BOOT, seed=8)
    assert all(o["ci_low"] != r["ci_low"] for o, r in zip(other, rows, strict=True))


def test_pair_seed_is_stable_across_processes():
    # crc32 of the names, not Python's hash(), which changes with PYTHONHASHSEED
    code = "from imgep.stats import pair_seed; print(pair_seed(3, 'RGE-VAE', 'RPE'))"
    outputs = {
        subprocess.run(
            [sys.executable, "-c", code],
            env={**os.environ, "PYTHONHASHSEED": s},
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for s in ("1", "2")
    }
    assert outputs == {f"{pair_seed(3, 'RGE-VAE', 'RPE')}\n"}
    assert pair_seed(3, "RGE-VAE", "RPE") != pair_seed(3, "RPE", "RGE-VAE")
    assert pair_seed(3, "RGE-VAE", "RPE") != pair_seed(4, "RGE-VAE", "RPE")


def test_unknown_name_raises_naming_it_and_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown algorithm 'IMGEP'; known: 'RPE', 'RGE-VAE', 'RGE-EFR'"):
        pairwise_tests(FINAL, [("RGE-VAE", "RPE"), ("IMGEP", "RPE")], n_boot=10)


def test_csv_round_trip_and_markdown(tmp_path):
    rows = pairwise_tests(FINAL, PAIRS, n_boot=N_BOOT) + [
        welch_test([0.3, 0.3], [0.3, 0.3, 0.3], name_a="a, with comma", name_b='b "quoted" | pipe', n_boot=10)
    ]
    csv_path, md_path = tmp_path / "out" / "stats.csv", tmp_path / "md" / "deep" / "stats.md"
    write_tables(rows, csv_path, md_path)
    back = read_table(csv_path)
    assert len(back) == len(rows)
    for got, want in zip(back, rows, strict=True):
        assert tuple(got) == COLUMNS
        assert all(same(got[c], want[c]) and type(got[c]) is type(want[c]) for c in COLUMNS), (got, want)
    assert sorted(p.name for p in csv_path.parent.iterdir()) == ["stats.csv"]  # no temporary file left behind

    text = md_path.read_text(encoding="utf-8")
    assert text == format_markdown(rows)
    lines = text.splitlines()
    assert len(lines) == 2 + len(rows)
    assert all(line.startswith("|") and line.endswith("|") for line in lines)
    assert len({line.replace(r"\|", "").count("|") for line in lines}) == 1  # same number of cells on every line
    assert "95% CI" in lines[0]
    p = rows[0]["p"]
    assert p < 1e-3 and f" {p:.1e} " in lines[2]


def test_markdown_formats_numbers():
    row = {
        "a": "RGE-VAE",
        "b": "RPE",
        "n_a": 10,
        "n_b": 8,
        "mean_a": 0.61234,
        "std_a": 0.04567,
        "mean_b": 0.1,
        "std_b": 0.0123,
        "difference": 0.51234,
        "t": 31.456,
        "df": 12.3456,
        "p": 2.1e-05,
        "hedges_g": 4.5678,
        "ci_low": 0.48123,
        "ci_high": 0.54321,
        "n_boot": 10000,
        "confidence": 0.95,
    }
    line = format_markdown([row, {**row, "p": 0.04321}]).splitlines()
    assert line[2] == (
        "| RGE-VAE | RPE | 10 / 8 | 0.612 ± 0.046 | 0.100 ± 0.012 | 0.512 | 31.46 | 12.3 | 2.1e-05 | 4.57 "
        "| [0.481, 0.543] |"
    )
    assert "| 0.043 |" in line[3]
    assert len(format_markdown([]).splitlines()) == 2
