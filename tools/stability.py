"""The stability suite: where each method of ``softocc.sample`` fails, and what it does there.

    python tools/stability.py [--out out/stability] [--quick] [--docs]

Runs the sweeps of ``softocc.validation`` (its docstring defines the scenes, truths and
metrics) and writes ``stability.csv``, ``stability.md`` and ``stability.png`` into
``--out``; ``--docs`` also writes ``docs/stability.md`` and ``docs/stability.png``.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import time
from pathlib import Path

import numpy as np

from softocc.sampling import sample
from softocc.scene.model import Scene
from softocc.validation.runs import FAIL, Run, behaviour, ranges, run_all
from softocc.validation.scenes import probe_patch, quad_light
from softocc.validation.sweeps import C_DEG, Sweep

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------------
# Reporting.


def markdown(results: list[tuple[Sweep, list[Run]]], camera: dict[str, float],
             header: str) -> str:
    """The report: a summary table per sweep and its error / jitter by sweep point."""
    lines = [header, ""]
    for sw, runs in results:
        xs = np.array([c.x for c in sw.cases])
        se = max(float((np.array([c.truth_stderr for c in sw.cases])
                        / np.maximum(np.array([c.unshadowed for c in sw.cases]), 1e-300)).max()),
                 0.0)
        lines += [f"## {sw.title}", "", f"x = {sw.xlabel}; truth: {sw.truth}"
                  + (f" (largest stderr / unshadowed: {se:.1e})" if se > 0 else "")
                  + f"; {sw.cases[0].truth.shape[1]} probes per point.", ""]
        if sw.note:
            lines += [sw.note, ""]
        flick = sw.key.startswith("flicker")
        lines += ["| method | worst error where valid | failure region (error > "
                  f"{FAIL:g} or missed) | behaviour there |", "|---|---:|---|---|"]
        for r in runs:
            ok = ~r.fails
            worst = f"{r.error[ok].max():.2e}" if ok.any() else "-"
            lines.append(f"| {r.label} | {worst} | {ranges(xs, r.fails)} | "
                         f"{behaviour(sw, r)} |")
        lines += ["", ("error (mean |dE - dE_true| per frame) / rms dE over rms dE_true, "
                       "in units of the unshadowed irradiance" if flick else
                       "error / jitter (std over probes), in units of the unshadowed "
                       "irradiance") + "; `!` = fails:", "",
                  "| x | " + ("true rms dE | " if flick else "")
                  + " | ".join(r.label for r in runs) + " |",
                  "|---:|" + "---:|" * (len(runs) + flick)]
        for i, x in enumerate(xs):
            cells = [f"{r.error[i]:.1e} / {r.jitter[i]:.1e}{' !' if r.fails[i] else ''}"
                     for r in runs]
            if flick:
                c = sw.cases[i]
                d = np.diff(c.truth, axis=0) / np.maximum(c.unshadowed[1:], 1e-300)
                cells.insert(0, f"{np.sqrt((d ** 2).mean()):.1e}")
            lines.append(f"| {x:g} | " + " | ".join(cells) + " |")
        lines.append("")
    if camera:
        lines += ["## camera moving by 1e-3 per frame (perspective mode)", "",
                  "Largest change of a vertex's irradiance between consecutive frames "
                  "(true change: 0):", "", "| method | largest change |", "|---|---:|"]
        lines += [f"| {k} | {v:.1e} |" for k, v in camera.items()]
        lines.append("")
    return "\n".join(lines)


# The chart's method families (label prefix, legend label, colour) and estimator markers.
CHART_FAMILIES = (("hq auto", "hq, resolution=\"auto\"", "C2"), ("hq", "hq, fixed R", "C0"),
                  ("lq5", "lq5", "C4"), ("lq", "lq", "C5"))
CHART_MARKERS = (("ratio", "o"), ("weighted", "s"), ("weighted_ratio", "^"))


def _chart_style(label: str) -> tuple[str, str, str]:
    """(colour, marker, line style) of a configuration label: colour by method family,
    marker by estimator, dashed for the lower resolution of a family (R = 8, tol=1e-2)."""
    colour = next(c for prefix, _, c in CHART_FAMILIES if label.startswith(prefix))
    words = label.split()
    est = words[-1] if words[-1] in ("weighted", "weighted_ratio") else "ratio"
    low = "R=8" in words or "tol=1e-2" in words
    return colour, dict(CHART_MARKERS)[est], "--" if low else "-"


def chart(results: list[tuple[Sweep, list[Run]]], path: Path) -> None:
    """Error against the sweep parameter, one panel per sweep: colour by method family,
    marker by estimator, dashed for the lower resolution; the failure region (error >
    FAIL) shaded; errors below 1e-7 drawn at 1e-7, 'exact'."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.lines
    import matplotlib.patches
    import matplotlib.pyplot as plt

    cols = 4
    rows = -(-(len(results) + 1) // cols)  # one cell kept for the legend
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    for ax, (sw, runs) in zip(axes.ravel(), results, strict=False):
        xs = np.array([c.x for c in sw.cases])
        ax.axhspan(FAIL, 10, color="#f4d6d6", lw=0, zorder=0)
        ax.axhline(FAIL, color="#c44", lw=0.7, zorder=1)
        for r in runs:
            colour, marker, ls = _chart_style(r.label)
            y = np.maximum(r.error, 1e-7)
            ax.plot(xs, y, ls=ls, color=colour, lw=1.1, marker=marker, ms=3.5,
                    alpha=0.85, zorder=2)
        for x, lab in sw.marks:
            ax.axvline(x, color="0.5", ls=":", lw=0.8, zorder=1)
            ax.annotate(lab, (x, 0.03), xycoords=("data", "axes fraction"), fontsize=6.5,
                        rotation=90, va="bottom", ha="right", color="0.3")
        ax.set_xscale(sw.xscale)
        ax.set_yscale("log")
        ax.set_ylim(5e-8, 3)
        ax.set_yticks([1e-7, 1e-5, 1e-3, 1e-1, 1])
        ax.set_yticklabels(["exact", "1e-5", "1e-3", "0.1", "1"])
        ax.set_title(sw.title, fontsize=9)
        ax.set_xlabel(sw.xlabel, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(results):]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("error (× unshadowed E)", fontsize=8)
    labels = list(dict.fromkeys(r.label for _, runs in results for r in runs))
    fams = [(lab, c) for prefix, lab, c in CHART_FAMILIES
            if any(x.startswith(prefix) for x in labels)]
    handles = [matplotlib.lines.Line2D([], [], color=c, lw=2, label=lab) for lab, c in fams]
    handles += [matplotlib.lines.Line2D([], [], ls="", marker=m, color="0.3", label=e)
                for e, m in CHART_MARKERS]
    handles += [matplotlib.lines.Line2D([], [], ls="-", color="0.3", label="R=32 (hq, lq5), "
                                        "R=256 (lq), tol=1e-3"),
                matplotlib.lines.Line2D([], [], ls="--", color="0.3", label="R=8, tol=1e-2"),
                matplotlib.patches.Patch(color="#f4d6d6", label=f"fails: error > {FAIL:g}")]
    legend_ax = axes.ravel()[len(results)]
    legend_ax.legend(handles=handles, loc="center", fontsize=8, frameon=False,
                     title="method (colour), estimator (marker)", title_fontsize=8)
    fig.suptitle("softocc stability sweeps: error against each method's breaking parameter "
                 "(lower is better; shaded: fails)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    """Run the sweeps and write the CSV, the markdown report and the chart."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/stability")
    ap.add_argument("--quick", action="store_true", help="few points and methods (a smoke run)")
    ap.add_argument("--docs", action="store_true",
                    help="also write docs/stability.md and docs/stability.png")
    ap.add_argument("--only", nargs="*", help="sweep keys to run (and 'camera')")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sample(Scene((probe_patch((0, 0, 0), 0.1, 1),), (quad_light((1, 1), (0, 0, 2)),)),
           mode="global")  # compile before timing anything
    t = time.perf_counter()
    results, camera = run_all(args.quick, only=args.only)
    took = time.perf_counter() - t
    with open(out / "stability.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["sweep", "x", "method", "error", "bias", "jitter", "missed", "fails",
                    "fallbacks", "warnings", "nonfinite"])
        for sw, runs in results:
            for r in runs:
                for i, c in enumerate(sw.cases):
                    w.writerow([sw.key, c.x, r.label, r.error[i], r.bias[i], r.jitter[i],
                                r.missed[i], bool(r.fails[i]), r.fallbacks[i],
                                len(r.warned[i]), r.nonfinite[i]])
    labels = [r.label for r in results[0][1]] if results else []
    header = ("# Stability: where each method fails\n\nGenerated by `python tools/"
              f"stability.py{' --quick' if args.quick else ''}{' --docs' if args.docs else ''}`"
              f" ({took:.0f} s on this machine); methods: {', '.join(labels)}; C = {C_DEG:g}; "
              "global mode.  Error = mean |E - E_true| over the probes in units of their "
              "unshadowed irradiance (1 = the light lost); jitter = its "
              "standard deviation over the probes; a point fails above "
              f"{FAIL:g} or when a lit probe got no light at all.  The "
              "definitions, scenes and truths are in the docstrings of softocc/validation.\n\n"
              "![error against each sweep's parameter](stability.png)")
    text = markdown(results, camera, header)
    (out / "stability.md").write_text(text)
    chart(results, out / "stability.png")
    if args.docs:
        (ROOT / "docs").mkdir(parents=True, exist_ok=True)
        (ROOT / "docs" / "stability.md").write_text(text)
        shutil.copyfile(out / "stability.png", ROOT / "docs" / "stability.png")
    print(text)
    print(f"wrote {out / 'stability.csv'}, {out / 'stability.md'}, {out / 'stability.png'}")


if __name__ == "__main__":
    main()
