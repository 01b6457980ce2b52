"""`format_table`: a `run_bench` result as the fixed-width text table `jaxchair bench` prints."""

from __future__ import annotations

from typing import Any

from jaxchair.bench._checks import WRONG
from jaxchair.bench._peers import SKIP_NOTE

# Repeats further apart than this say the machine itself moved during the run.
NOISY_SPREAD = 0.15
# The ratio columns, in order: `vs_<name>` of each row.
_VS = ("numpy", "numba", "diffrax", "scipy")


def format_table(result: dict[str, Any]) -> str:
    """The benchmark as a fixed-width text table, with machine, checks, FLOPs and targets."""
    skipped = [r["impl"] for r in result["results"] if r["status"] == "skipped"]
    lines = _header(result) + _results(result["results"], skipped)
    lines += [f"{name}: skipped ({SKIP_NOTE})" for name in skipped]
    lines += [
        "",
        "mem MiB: numpy = tracemalloc peak of a 3-step run; jaxchair = XLA temp buffers per "
        "device. RSS MiB: process ru_maxrss so far (checks, scipy, then numpy and jaxchair interleaved).",
        "",
        "checks (before timing, against jaxchair.simulate float64; last scenario falls):",
    ]
    lines += _checks(result["checks"])
    lines += _flops(result.get("flops") or {}, max(result["settings"]["batch_sizes"]))
    lines += _sweeps(result.get("sweeps") or {})
    lines += _targets(result)
    lines.append(f"\ntotal {result['total_s']:.1f} s")
    return "\n".join(lines)


def _fmt(value: Any, spec: str, width: int) -> str:
    if value is None:
        return "-".rjust(width)
    return format(value, spec).rjust(width)


def _header(result: dict[str, Any]) -> list[str]:
    """What was run, on which machine, and the results' column titles."""
    m, s = result["machine"], result["settings"]
    lines = [
        f"jaxchair bench: {s['model']} + {s['controller']}, {s['mode']}, dt = {s['dt']} s, "
        f"unit: {s['unit']}",
        f"machine: {m['cpu_model']} ({m['cpu_count']} cores, {m['cpus_usable']} usable), "
        f"{m['platform']}, load {m['load_average_1_5_15']} -> {m.get('load_average_end')}",
        f"versions: jax {m['jax']}, jaxlib {m['jaxlib']}, numpy {m['numpy']}, "
        f"scipy {m['scipy']}, python {m['python']}; XLA_FLAGS={m['XLA_FLAGS']!r}; "
        f"devices {m['jax_devices']}",
        "",
        f"{'impl':<9} {'dtype':<8} {'batch':>6} {'steps':>6} {'scen-steps/s':>13}"
        + "".join(f"{'vs ' + name:>11}" for name in _VS)
        + f" {'median s':>9} {'compile s':>9} {'dev':>3} {'RSS MiB':>8} {'mem MiB':>8}",
    ]
    return [*lines, "-" * len(lines[-1])]


def _ratio(row: dict[str, Any], name: str, skipped: list[str]) -> str:
    """A `vs <name>` cell: the ratio, "skipped" where that peer is not installed, else "-"."""
    value = row.get(f"vs_{name}")
    if value is not None:
        return f"{_fmt(value, '.4g' if name == 'scipy' else '.3g', 9)}x"
    # Only where a ratio would stand: the peers time float64, at the batch sizes.
    if name in skipped and row["status"] == "ok" and row["dtype"] == "float64":
        if row["impl"] not in (name, "scipy"):
            return "skipped".rjust(10)
    return "-".rjust(9) + " "


def _results(rows: list[dict[str, Any]], skipped: list[str]) -> list[str]:
    """One line per row; a row that was not timed shows its status (and why); `skipped`:
    the peers not installed, whose columns say so."""
    lines = []
    for r in rows:
        if r["status"] != "ok":
            rate = r["status"].rjust(13)
        else:
            rate = _fmt(r["steps_per_s"], ".4g", 13)
        mem = r["tracemalloc_peak_mib"] if r["impl"] == "numpy" else r["xla_temp_mib"]
        lines.append(
            f"{r['impl']:<9} {r['dtype']:<8} {_fmt(r['batch'], 'd', 6)} "
            f"{_fmt(r['steps'], 'd', 6)} {rate}"
            + "".join(f" {_ratio(r, name, skipped)}" for name in _VS)
            + f" {_fmt(r['median_s'], '.3f', 9)} {_fmt(r['compile_s'], '.2f', 9)} "
            f"{_fmt(r['devices'], 'd', 3)} {_fmt(r['peak_rss_mib'], '.0f', 8)} "
            f"{_fmt(mem, '.2f', 8)}"
            + (f"  ({r['note']})" if r["note"] and r["status"] != "ok" else "")
        )
    return lines


def _checks(checks: dict[str, dict[str, Any]]) -> list[str]:
    lines = []
    for key, c in checks.items():
        verdict = "ok" if c["ok"] else WRONG
        lines.append(
            f"  {key:<16} {verdict:<5} worst scaled error {_fmt(c['worst_scaled_error'], '.2e', 9)}"
            f" ({c['worst_metric']}) <= rtol {c['rtol']:g} on {c['n_scenarios']} scenarios"
            + ("" if c["ok"] else ": " + "; ".join(c["failures"][:3]))
        )
    return lines


def _flops(fl: dict[str, Any], batch: int) -> list[str]:
    if fl.get("per_scenario_step") is None:
        return []
    iso = fl.get("isolated_step") or {}
    return [
        "",
        "XLA FLOPs per scenario-step, one isolated closed_loop step: "
        f"{_fmt(iso.get('xla_flops_per_scenario_step'), '.0f', 1)}; achieved "
        f"{_fmt(fl.get('achieved_gflop_s'), '.2f', 1)} GFLOP/s at the float64 rate "
        f"(the engine's own count at batch {batch}, "
        f"{fl['per_scenario_step']:.0f}, sees each loop body once)",
    ]


def _sweeps(sw: dict[str, Any]) -> list[str]:
    lines = []
    if sw.get("grid"):
        g = sw["grid"]
        lines += [
            "",
            f"stability grid {g['grid'][0]} x {g['grid'][1]} x {len(g['controllers'])} "
            f"controllers, T = {g['T']:g} s: {g['differ']} of {g['scenarios']} balanced "
            f"verdicts differ in float32 ({g['differ_by_controller']}); compute "
            f"{g['compute_s']['float64']:.1f} s float64, {g['compute_s']['float32']:.1f} s "
            f"float32 ({g['float32_vs_float64_speed']:.2f}x)",
        ]
    if sw.get("time_to_map"):
        lines += _time_to_map(sw["time_to_map"])
    if sw.get("memory"):
        m = sw["memory"]
        lines.append(
            f"{m['samples']}-scenario sweep (QSMC, T = {m['T']:g} s, chunks of "
            f"{m['chunk_size']}) in a fresh process: peak RSS {m['peak_rss_mib']:.0f} MiB, "
            f"{m['wall_s']:.1f} s, of which compile {m['cold_compile_s']:.2f} s (cold)"
        )
    return lines


def _time_to_map(t: dict[str, Any]) -> list[str]:
    """The time-to-map rows: per controller, each mode's wall (compile included), steps
    integrated, float64 confirmations and verdicts unlike the float64 full-horizon map."""
    lines = [
        "",
        f"time to the {t['grid'][0]} x {t['grid'][1]} map, T = {t['T']:g} s (wall, compile "
        "included; verdicts against float64 with every step):",
        "",
        "| controller | impl | precision | stop at | wall s | compile s | steps run | "
        "float64 re-runs | verdicts differ |",
        "|---|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for controller, rows in t["controllers"].items():
        for r in rows:
            if "status" in r:
                lines.append(f"| {controller} | {r['impl']} | skipped ({r['status']}) |||||||")
                continue
            steps = r.get("lane_steps") or r["full_steps"]
            lines.append(
                f"| {controller} | {r['impl']} | {r['precision']} | {r['stop_at']} | "
                f"{r['wall_s']:.2f} | {_fmt(r.get('compile_s'), '.2f', 1)} | "
                f"{steps / r['full_steps']:.0%} | {r.get('confirmed', 0)} | "
                f"{r['verdicts_differ']} |"
            )
    return lines


def _targets(result: dict[str, Any]) -> list[str]:
    """The float32 / float64 ratio, then each target's verdict and evidence."""
    ratio = result["ratios"]["float32_vs_float64"]
    quick = (
        f" (a --quick smoke run: judged at batch {ratio['batch']}, not the issue's 16384)"
        if result["settings"].get("quick")
        else ""
    )
    lines = [
        "",
        f"float32 / float64 (jaxchair, batch {ratio['batch']}): "
        + ("-" if ratio["ratio"] is None else f"{ratio['ratio']:.2f}x"),
        "",
        "targets:" + quick,
    ]
    for name, t in result["targets"].items():
        met = {True: "met", False: "NOT met", None: "not measured"}[t["met"]]
        lines.append(
            f"  {name:<20} {t['target']:<66} measured {_fmt(t['measured'], '.4g', 8)}  {met}"
        )
        lines += [f"  {'':<20} {line}" for line in target_evidence(t)]
    return lines


def target_evidence(target: dict[str, Any]) -> list[str]:
    """Lines under a target: the round-by-round ratio, how far the repeats moved, and for a
    target not met, what that says about why."""
    lines = []
    paired, spread = target.get("paired"), target.get("spread") or {}
    if paired:
        lines.append(
            f"paired by round: median {paired['median']:.3g}, "
            f"range {paired['min']:.3g}-{paired['max']:.3g}"
        )
    spreads = {k: v for k, v in spread.items() if v is not None}
    if spreads:
        lines.append(
            "repeats' slowest/fastest - 1: "
            + ", ".join(f"{k} {100 * v:.0f} %" for k, v in spreads.items())
        )
    threshold, measured = target.get("threshold"), target.get("measured")
    if target.get("met") is False and threshold and measured:
        lines += _why_not_met(threshold, measured, paired, max(spreads.values(), default=None))
    return lines


def _why_not_met(
    threshold: float, measured: float, paired: dict[str, float] | None, moved: float | None
) -> list[str]:
    """Why a target was missed: the pairing, the machine's noise, or the engine's speed."""
    gap = threshold / measured - 1
    if paired and paired["median"] >= threshold:
        return [
            "why: round by round, each ratio taken under one machine state, the median "
            "meets the target; the ratio of medians pairs repeats from different rounds"
        ]
    if moved is not None and moved > max(gap, NOISY_SPREAD):
        return [
            f"why: undecided: the repeats moved by {100 * moved:.0f} %, more than the "
            f"{100 * gap:.0f} % gap, so this run cannot tell the machine's noise from "
            "a real shortfall; rerun when quiet, and see BENCHMARKS.md ('Why the "
            "ratios move so much')"
        ]
    if moved is not None:
        return [
            f"why: {100 * gap:.0f} % short, more than the repeats moved "
            f"({100 * moved:.0f} %): the engine's speed on this machine; see "
            "BENCHMARKS.md for what limits it"
        ]
    return []
