#!/usr/bin/env python3
"""Renders the five figures of a `chimera eval` report from results.json.

    python3 plot_report.py results.json OUTDIR

Writes into OUTDIR (file names = figure_specs() in report_markdown.cpp):
  fig1_accuracy_vs_query_age.png       acc 2m/90° vs query step, memory at the last step (Fig. 7 left)
  fig2_accuracy_vs_encoded_length.png  acc 2m/90° vs encoded length t (Fig. 7 right)
  fig3_accuracy_matrix.png             (memory step, query step) accuracy, one panel per model, and
                                       Chimera − Kinaema when both are there (Fig. 5)
  fig4_memory_stability.png            N_t over time (Fig. 8 left)
  fig5_token_change_histogram.png      per-token accumulated change / total change (Fig. 8 right)

Pixel sizes are fixed (never bbox_inches="tight") so callers can check them:
figures 1, 2, 4, 5 are LINE_SIZE; figure 3 is matrix_size(models with a matrix, difference panel?).
Curves carry Wilson 95 % intervals per point (a bin of few queries shows a wide one).
A model without data for a figure is left out of it; a figure with no data at
all still exists and says "not computed". Exit code 3 = matplotlib missing.
"""
import json
import math
import sys

MISSING_MATPLOTLIB = 3
DPI = 100
LINE_SIZE = (1000, 600)  # pixels (width, height)
METRIC = "2m_90deg"      # the accuracy the paper's curves report

FIGURES = [
    "fig1_accuracy_vs_query_age.png",
    "fig2_accuracy_vs_encoded_length.png",
    "fig3_accuracy_matrix.png",
    "fig4_memory_stability.png",
    "fig5_token_change_histogram.png",
]

# One look per model kind, so the teacher / History Transformer / Chimera / Kinaema read the same
# in every figure.
KIND_STYLE = {
    "teacher": dict(color="black", linestyle="--", marker="s"),
    "chimera": dict(color="tab:blue", linestyle="-", marker="o"),
    "kinaema": dict(color="tab:orange", linestyle="-", marker="^"),
    "history": dict(color="dimgray", linestyle=":", marker="D"),
}
EXTRA_COLORS = ["tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"]


def matrix_size(n_models, difference=False):
    """Pixel size of figure 3: one 420-px panel per model (and the difference panel) plus a colour
    bar column (and the difference's own colour bar)."""
    panels = max(n_models, 1) + (1 if difference else 0)
    return (420 * panels + 180 + (90 if difference else 0), 520)


def wilson_interval(within, total, z=1.96):
    """95 % Wilson score interval of within/total, in %; None without queries."""
    if total <= 0:
        return None
    p, n = within / total, float(total)
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100.0 * (centre - half), 100.0 * (centre + half)


def difference_pair(models):
    """(Chimera, Kinaema) models whose matrices share one grid, for figure 3's difference panel; or
    None. The first model of each kind, as the paper's figure compares the two."""
    chimera = next((m for m in models if m["kind"] == "chimera" and m["matrix"]["cells"]), None)
    kinaema = next((m for m in models if m["kind"] == "kinaema" and m["matrix"]["cells"]), None)
    if chimera is None or kinaema is None:
        return None
    a, b = chimera["matrix"], kinaema["matrix"]
    if a["memory_steps"] != b["memory_steps"] or a["query_step_edges"] != b["query_step_edges"]:
        return None
    return chimera, kinaema


def difference_grid(chimera, kinaema, idx):
    """Chimera − Kinaema accuracy (points) per cell, None where either has no query."""
    rows = []
    for ra, rb in zip(chimera["matrix"]["cells"], kinaema["matrix"]["cells"]):
        row = []
        for ca, cb in zip(ra, rb):
            pa, pb = percent(ca, idx), percent(cb, idx)
            row.append(None if pa is None or pb is None else pa - pb)
        rows.append(row)
    return rows


def token_hist_xmax(models):
    """Figure 5's x range: the upper edge of the last bin any model fills."""
    top = 0.0
    for m in models:
        s = m["stability"]
        filled = [k for k, c in enumerate(s["token_change_counts"]) if c > 0]
        if filled:
            top = max(top, s["token_change_edges"][filled[-1] + 1])
    return top or None


def styles(models):
    """Per-model line style: by kind, with a fresh colour for repeated kinds."""
    seen, out, extra = set(), [], iter(EXTRA_COLORS * 10)
    for m in models:
        style = dict(KIND_STYLE.get(m["kind"], dict(linestyle="-", marker="o")))
        if m["kind"] in seen or "color" not in style:
            style["color"] = next(extra)
        seen.add(m["kind"])
        out.append(style)
    return out


def percent(acc, index):
    """Accuracy in % from the counts (None when no query was counted)."""
    total = acc["total"]
    return 100.0 * acc["within"][index] / total if total > 0 else None


def plot_with_intervals(ax, accs, xs, idx, style, label_text):
    """Accuracy points (those with queries) with their Wilson 95 % intervals as error bars."""
    pts = [(x, percent(a, idx), wilson_interval(a["within"][idx], a["total"])) for x, a in zip(xs, accs)
           if percent(a, idx) is not None]
    if not pts:
        return False
    x = [p[0] for p in pts]
    y = [p[1] for p in pts]
    # max(0, ...): at 0 % or 100 % the interval's end equals the point up to rounding
    err = [[max(0.0, p[1] - p[2][0]) for p in pts], [max(0.0, p[2][1] - p[1]) for p in pts]]
    ax.errorbar(x, y, yerr=err, capsize=3, elinewidth=1, label=label_text, **style)
    return True


def new_figure(plt, size):
    return plt.figure(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI)


def no_data(ax, what):
    ax.text(0.5, 0.5, f"{what}: not computed for any model", ha="center", va="center",
            transform=ax.transAxes, fontsize=13, color="gray")


def label(m):
    return m["name"]


def fig_query_age(plt, results, idx, out):
    fig = new_figure(plt, LINE_SIZE)
    ax = fig.add_subplot(1, 1, 1)
    plotted, memory_steps = 0, set()
    for m, st in zip(results["models"], styles(results["models"])):
        qa = m["query_age"]
        edges, bins = qa["query_step_edges"], qa["bins"]
        if not plot_with_intervals(ax, bins, edges[1:], idx, st, f"{label(m)} ($M_{{{qa['memory_step']}}}$)"):
            continue
        memory_steps.add(qa["memory_step"])
        plotted += 1
    title = "Accuracy (2m/90°) vs query age, memory at the last step"
    if len(memory_steps) == 1:
        T = memory_steps.pop()
        title += f" ($M_{{{T}}}$)"
        ax.set_xlim(0, T)
        top = ax.secondary_xaxis("top", functions=(lambda x, T=T: T - x, lambda a, T=T: T - a))
        top.set_xlabel("query age $T - t'$ (steps)")
    ax.set_title(title)
    ax.set_xlabel("query step $t'$ (upper edge of the query bin)")
    ax.set_ylabel("accuracy 2m/90° (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    if plotted:
        ax.legend(loc="best")
    else:
        no_data(ax, "accuracy vs query age")
    fig.savefig(out, dpi=DPI)
    plt.close(fig)


def fig_encoded_length(plt, results, idx, out):
    fig = new_figure(plt, LINE_SIZE)
    ax = fig.add_subplot(1, 1, 1)
    plotted = 0
    for m, st in zip(results["models"], styles(results["models"])):
        el = m["encoded_length"]
        if not plot_with_intervals(ax, el["accuracy"], el["steps"], idx, st, label(m)):
            continue
        plotted += 1
    ax.set_title(r"Accuracy (2m/90°) vs encoded sequence length $t$ (memory $M_t$, queries $\leq t$)")
    ax.set_xlabel("encoded sequence length $t$ (steps)")
    ax.set_ylabel("accuracy 2m/90° (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    if plotted:
        ax.legend(loc="best")
    else:
        no_data(ax, "accuracy vs encoded length")
    fig.savefig(out, dpi=DPI)
    plt.close(fig)


def fig_matrix(plt, np, results, idx, out):
    models = [m for m in results["models"] if m["matrix"]["cells"]]
    pair = difference_pair(models)
    w, h = matrix_size(len(models), difference=pair is not None)
    fig = new_figure(plt, (w, h))
    if not models:
        no_data(fig.add_subplot(1, 1, 1), "accuracy matrix")
        fig.savefig(out, dpi=DPI)
        plt.close(fig)
        return
    # Fixed panel geometry (fractions of the figure) so every panel has the same size.
    panel_w, left0, bottom, top = 300 / w, 80 / w, 0.14, 0.84
    cmap = plt.get_cmap("viridis").copy()
    cmap.set_bad("white")
    image = None
    for k, m in enumerate(models):
        mx = m["matrix"]
        edges = mx["query_step_edges"]
        grid = np.array([[percent(c, idx) if percent(c, idx) is not None else np.nan for c in row]
                         for row in mx["cells"]], dtype=float)
        ax = fig.add_axes([left0 + k * 420 / w, bottom, panel_w, top - bottom])
        # Shared colour scale 0..100 % across panels (the point of the comparison).
        image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap, vmin=0, vmax=100,
                          interpolation="nearest")
        nq, nm = grid.shape[1], grid.shape[0]
        xt = range(nq) if nq <= 10 else range(0, nq, math.ceil(nq / 10))
        yt = range(nm) if nm <= 10 else range(0, nm, math.ceil(nm / 10))
        ax.set_xticks(list(xt))
        ax.set_xticklabels([str(edges[j + 1]) for j in xt], rotation=45, fontsize=8)
        ax.set_yticks(list(yt))
        ax.set_yticklabels([str(mx["memory_steps"][i]) for i in yt], fontsize=8)
        if nm * nq <= 100:  # small matrices: print the numbers too
            for i in range(nm):
                for j in range(nq):
                    if not np.isnan(grid[i, j]):
                        ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=7,
                                color="white" if grid[i, j] < 50 else "black")
        ax.set_title(label(m), fontsize=11)
        ax.set_xlabel("query step $t'$ (bin upper edge)")
        if k == 0:
            ax.set_ylabel("memory step $t$")
    if pair is not None:
        # The paper's Fig. 5 third panel: where in (t, t') the distilled student gains over Kinaema.
        diff = np.array([[np.nan if v is None else v for v in row] for row in difference_grid(*pair, idx)], dtype=float)
        reach = max(10.0, float(np.nanmax(np.abs(diff))) if np.isfinite(diff).any() else 10.0)
        ax = fig.add_axes([left0 + len(models) * 420 / w, bottom, panel_w, top - bottom])
        diverging = plt.get_cmap("RdBu").copy()
        diverging.set_bad("white")
        diff_image = ax.imshow(np.ma.masked_invalid(diff), origin="lower", aspect="auto", cmap=diverging, vmin=-reach,
                               vmax=reach, interpolation="nearest")
        edges, steps = pair[0]["matrix"]["query_step_edges"], pair[0]["matrix"]["memory_steps"]
        ax.set_xticks(range(diff.shape[1]))
        ax.set_xticklabels([str(e) for e in edges[1:]], rotation=45, fontsize=8)
        ax.set_yticks(range(diff.shape[0]))
        ax.set_yticklabels([str(t) for t in steps], fontsize=8)
        if diff.size <= 100:
            for i in range(diff.shape[0]):
                for j in range(diff.shape[1]):
                    if not np.isnan(diff[i, j]):
                        ax.text(j, i, f"{diff[i, j]:+.0f}", ha="center", va="center", fontsize=7,
                                color="white" if abs(diff[i, j]) > 0.6 * reach else "black")
        ax.set_title(f"{label(pair[0])} − {label(pair[1])}", fontsize=11)
        ax.set_xlabel("query step $t'$ (bin upper edge)")
        dcax = fig.add_axes([(w - 180) / w, bottom, 18 / w, top - bottom])
        fig.colorbar(diff_image, cax=dcax, label="difference (points)")
    cax = fig.add_axes([(w - 90) / w, bottom, 18 / w, top - bottom])
    fig.colorbar(image, cax=cax, label="accuracy 2m/90° (%)")
    fig.suptitle("Accuracy (2m/90°) by memory step and query step", fontsize=13)
    fig.savefig(out, dpi=DPI)
    plt.close(fig)


def fig_stability(plt, results, out):
    fig = new_figure(plt, LINE_SIZE)
    ax = fig.add_subplot(1, 1, 1)
    plotted, values = 0, []
    for m, st in zip(results["models"], styles(results["models"])):
        s = m["stability"]
        if not s["steps"]:
            continue
        st = dict(st)
        what = f"{s['episodes']} episodes"
        if s.get("sampling") == "prefixes":
            # The teacher: B~_t recomputed per prefix, N_t only at the memory grid steps: points and lines.
            what += ", bottleneck of prefix t vs t-1"
        else:
            st.pop("marker", None)  # one point per step: lines only
        ax.plot(s["steps"], s["normalized_update_norm"], label=f"{label(m)} ({what})", **st)
        values += [v for v in s["normalized_update_norm"] if v is not None]
        plotted += 1
    ax.set_title(r"Memory stability: normalized memory update norm $\mathcal{N}_t$")
    ax.set_xlabel("time step $t$")
    ax.set_ylabel(r"$\mathcal{N}_t = \Vert M_t - M_{t-1} \Vert_1 \,/\, \eta$")
    ax.grid(alpha=0.3)
    if plotted:
        # N_t falls by orders of magnitude after the first steps (and a teacher's and a student's
        # differ as much): a log axis shows the whole curve once the range exceeds 100x.
        positive = [v for v in values if v > 0]
        if positive and len(positive) == len(values) and max(positive) > 100 * min(positive):
            ax.set_yscale("log")
        else:
            ax.set_ylim(bottom=0)
        ax.legend(loc="best")
    else:
        no_data(ax, "N_t")
    fig.savefig(out, dpi=DPI)
    plt.close(fig)


def fig_token_hist(plt, results, out):
    fig = new_figure(plt, LINE_SIZE)
    ax = fig.add_subplot(1, 1, 1)
    models = [(m, st) for m, st in zip(results["models"], styles(results["models"]))
              if m["stability"]["token_change_counts"] and sum(m["stability"]["token_change_counts"]) > 0]
    tokens = set()
    for m, st in models:
        s = m["stability"]
        edges, counts = s["token_change_edges"], s["token_change_counts"]
        total = sum(counts)
        # Fraction of tokens per bin; translucent filled steps so overlapping models stay readable.
        ax.stairs([c / total for c in counts], edges, fill=True, color=st["color"], alpha=0.12)
        ax.stairs([c / total for c in counts], edges, color=st["color"], linewidth=2,
                  linestyle=st.get("linestyle", "-"), label=f"{label(m)} ({s['token_change_episodes']} episodes)")
        tokens.add(s["tokens"])
    if len(tokens) == 1:
        B = tokens.pop()
        if B > 0:
            ax.axvline(1.0 / B, color="gray", linestyle=":", label=f"uniform (1/B = 1/{B})")
    ax.set_title("Per-token accumulated change over a trajectory (normalized by total change)")
    ax.set_xlabel("token's share of the total memory change")
    ax.set_ylabel("fraction of tokens")
    ax.grid(alpha=0.3)
    if models:
        xmax = token_hist_xmax([m for m, _ in models])
        if xmax:
            ax.set_xlim(0, xmax * 1.05)  # the data's range, not the histogram's (mostly empty) one
        ax.legend(loc="best")
    else:
        no_data(ax, "token change")
    fig.savefig(out, dpi=DPI)
    plt.close(fig)


def main(argv):
    if len(argv) != 3:
        print("usage: plot_report.py results.json OUTDIR", file=sys.stderr)
        return 2
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError as e:
        print(f"plot_report.py: matplotlib is missing ({e}); pip install matplotlib", file=sys.stderr)
        return MISSING_MATPLOTLIB
    import os

    path, out_dir = argv[1], argv[2]
    try:
        with open(path) as f:
            results = json.load(f)
    except (OSError, ValueError) as e:
        print(f"{path}: cannot read results: {e}", file=sys.stderr)
        return 1
    if results.get("schema") != "chimera.eval_results":
        print(f"{path}: not a chimera.eval_results file", file=sys.stderr)
        return 1
    names = [t["name"] for t in results["thresholds"]]
    if METRIC not in names:
        print(f"{path}: threshold {METRIC} missing", file=sys.stderr)
        return 1
    idx = names.index(METRIC)
    os.makedirs(out_dir, exist_ok=True)
    out = [os.path.join(out_dir, f) for f in FIGURES]
    fig_query_age(plt, results, idx, out[0])
    fig_encoded_length(plt, results, idx, out[1])
    fig_matrix(plt, np, results, idx, out[2])
    fig_stability(plt, results, out[3])
    fig_token_hist(plt, results, out[4])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
