"""The ratios between the timed rows, and the issue's targets judged on them."""

from __future__ import annotations

from typing import Any

from jaxchair.bench._timing import paired_ratio, repeat_spread

# The targets (float64, at the largest batch: 16384 in the issue): what each says,
# its threshold, and whether a larger measurement is the better one.
TARGETS = {
    "jaxchair_vs_numpy": (">= 10x the NumPy baseline (float64, batch {batch})", 10, True),
    "jaxchair_vs_numba": (">= 3x the numba kernel on all cores (float64, batch {batch})", 3, True),
    "jaxchair_vs_scipy": (
        ">= 1000x the scipy loop per scenario-step (float64, batch {batch})",
        1000,
        True,
    ),
    "float32_vs_float64": (">= 1.7x (jaxchair, batch {batch})", 1.7, True),
    "first_compile_s": ("<= 5 s (first compile in a fresh process, no cache)", 5, False),
    "cached_compile_s": ("<= 1 s (a compile again, from the persistent cache)", 1, False),
    "float32_verdicts": (">= 99.5 % same balanced verdict in float32, stability grid", 0.995, True),
    "sweep_peak_rss_gib": ("<= 2 GiB peak RSS of a 10^6-scenario sweep", 2, False),
    "qsmc_map_vs_numba": (
        ">= 4x numba (every step) to the QSMC stability map, wall, identical verdicts",
        4,
        True,
    ),
    "auto_verdicts": ("0 verdicts unlike float64 with precision auto, stability grid", 0, False),
}

Rows = list[dict[str, Any]]

# The baselines timed at every batch size, each a `vs_<name>` column of the table.
SAME_BATCH = ("numpy", "numba", "diffrax")


def judge_target(name: str, measured: float | None, batch: int, **evidence: Any) -> dict:
    """A target's entry in the result: its text, threshold, the measurement and verdict."""
    text, threshold, larger_better = TARGETS[name]
    met = None
    if measured is not None:
        met = measured >= threshold if larger_better else measured <= threshold
    return {
        "target": text.format(batch=batch),
        "threshold": threshold,
        "measured": measured,
        "met": met,
        **evidence,
    }


def _by_key(rows: Rows) -> dict[tuple[str, str, int | None], dict[str, Any]]:
    return {(r["impl"], r["dtype"], r["batch"]): r for r in rows}


def _engine_rows(by_key: dict, batch: int) -> tuple[dict | None, dict | None]:
    """The engine's float64 and float32 rows at `batch` (None where absent)."""
    return by_key.get(("jaxchair", "float64", batch)), by_key.get(("jaxchair", "float32", batch))


def engine_rate(rows: Rows, batch: int) -> float | None:
    """The engine's rate at `batch`: of its float64 row if it has one, else float32's."""
    f64, f32 = _engine_rows(_by_key(rows), batch)
    return (f64 or f32 or {}).get("steps_per_s")


def rate_ratios(rows: Rows, batch: int) -> dict[str, Any]:
    """Fill in each timed row's `vs_numpy`, `vs_numba`, `vs_diffrax` (that baseline's row of
    the same dtype and batch; the peers have float64 rows only) and `vs_scipy`; bench.json's
    `ratios`: the engine's against each baseline, and float32's over float64's at `batch`."""
    by_key = _by_key(rows)
    scipy_rate = next((r["steps_per_s"] for r in rows if r["impl"] == "scipy"), None)
    ratios: dict[str, Any] = {f"jaxchair_vs_{base}": [] for base in (*SAME_BATCH, "scipy")}
    for r in rows:
        if r["steps_per_s"] is None or r["impl"] == "scipy":
            continue
        for name in SAME_BATCH:
            base = by_key.get((name, r["dtype"], r["batch"]))
            if name == r["impl"] or not (base and base["steps_per_s"]):
                continue
            r[f"vs_{name}"] = r["steps_per_s"] / base["steps_per_s"]
            if r["impl"] == "jaxchair":
                ratios[f"jaxchair_vs_{name}"].append(
                    {
                        "dtype": r["dtype"],
                        "batch": r["batch"],
                        "ratio": r[f"vs_{name}"],
                        "paired": paired_ratio(r, base),
                    }
                )
        if scipy_rate:
            r["vs_scipy"] = r["steps_per_s"] / scipy_rate
            if r["impl"] == "jaxchair":
                ratios["jaxchair_vs_scipy"].append(
                    {"dtype": r["dtype"], "batch": r["batch"], "ratio": r["vs_scipy"]}
                )
    f64, f32 = _engine_rows(by_key, batch)
    ratio = (
        f32["steps_per_s"] / f64["steps_per_s"]
        if f64 and f32 and f64["steps_per_s"] and f32["steps_per_s"]
        else None
    )
    paired = paired_ratio(f32, f64) if f64 and f32 else None
    ratios["float32_vs_float64"] = {"batch": batch, "ratio": ratio, "paired": paired}
    return ratios


def judge_targets(
    rows: Rows,
    ratios: dict[str, Any],
    sweeps: dict[str, Any],
    first_compile_s: float | None,
    batch: int,
) -> dict[str, dict[str, Any]]:
    """Every target, judged at `batch` on the rows (after `rate_ratios`), the sweep-level
    measurements and this process's first compile, with the evidence of the speed ones."""
    by_key = _by_key(rows)
    f64, f32 = _engine_rows(by_key, batch)
    np64 = by_key.get(("numpy", "float64", batch))
    nb64 = by_key.get(("numba", "float64", batch))
    f32_vs_f64 = ratios["float32_vs_float64"]
    g, mem = sweeps["grid"], sweeps["memory"]
    targets = {
        "jaxchair_vs_numpy": judge_target(
            "jaxchair_vs_numpy",
            (f64 or {}).get("vs_numpy"),
            batch,
            paired=paired_ratio(f64, np64) if f64 and np64 else None,
            spread={"jaxchair": repeat_spread(f64), "numpy": repeat_spread(np64)},
        ),
        "jaxchair_vs_numba": judge_target(
            "jaxchair_vs_numba",
            (f64 or {}).get("vs_numba"),
            batch,
            paired=paired_ratio(f64, nb64) if f64 and nb64 else None,
            spread={"jaxchair": repeat_spread(f64), "numba": repeat_spread(nb64)},
        ),
        "jaxchair_vs_scipy": judge_target("jaxchair_vs_scipy", (f64 or {}).get("vs_scipy"), batch),
        "float32_vs_float64": judge_target(
            "float32_vs_float64",
            f32_vs_f64["ratio"],
            batch,
            paired=f32_vs_f64["paired"],
            spread={"float32": repeat_spread(f32), "float64": repeat_spread(f64)},
        ),
        "first_compile_s": judge_target(
            "first_compile_s",
            mem and mem["cold_compile_s"],
            batch,
            in_this_process=first_compile_s,
        ),
        "cached_compile_s": judge_target("cached_compile_s", sweeps["cached_compile_s"], batch),
        "float32_verdicts": judge_target("float32_verdicts", g and g["agree_fraction"], batch),
        "sweep_peak_rss_gib": judge_target(
            "sweep_peak_rss_gib", mem and mem["peak_rss_mib"] / 1024, batch
        ),
    }
    targets.update(_map_targets(sweeps.get("time_to_map"), batch))
    if g:
        targets["float32_verdicts"]["target"] += f" {g['grid'][0]} x {g['grid'][1]}"
    if mem and mem["samples"] != 1_000_000:
        targets["sweep_peak_rss_gib"]["target"] += f" (here {mem['samples']} scenarios)"
    return targets


def _map_targets(t: dict[str, Any] | None, batch: int) -> dict[str, dict[str, Any]]:
    """The time-to-map targets: QSMC's default map (early exit, float64) against numba's
    (None where numba is skipped or a verdict differs), and auto's differing verdicts."""
    ratio = auto = None
    if t:
        rows = t["controllers"].get("qsmc", [])
        mine = next(
            (r for r in rows if r.get("stop_at") == "fall" and r.get("precision") == "float64"),
            None,
        )
        numba = next((r for r in rows if r["impl"] == "numba" and "wall_s" in r), None)
        if mine and numba and mine["verdicts_differ"] == 0 and numba["verdicts_differ"] == 0:
            ratio = numba["wall_s"] / mine["wall_s"]
        auto = sum(
            r["verdicts_differ"]
            for rows in t["controllers"].values()
            for r in rows
            if r.get("precision") == "auto"
        )
    return {
        "qsmc_map_vs_numba": judge_target("qsmc_map_vs_numba", ratio, batch),
        "auto_verdicts": judge_target("auto_verdicts", auto, batch),
    }
