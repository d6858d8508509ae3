"""The one renderer of :class:`train.evaluation.engine.Scores`: Markdown, CSV, JSON and plots.

- :func:`md` is the one Markdown escaper. Names, command lines and reasons come from files and
  arguments the page does not control: :func:`md` writes control characters as visible escapes
  (``\\n``), ``&``, ``<``, ``>`` and ``~`` as HTML entities (no tag can open) and backslash-escapes
  the punctuation that would make markup, so a text is one line of literal text in a paragraph or a
  table cell (CommonMark and python-markdown, the site's, alike). :func:`fenced` puts a text into a
  code block the same way (control characters visible, a fence longer than any backtick run of the
  text), so nothing in it can close the fence;
- :func:`fmt` is the one number formatter (``n/a`` for NaN, ``inf`` for a diverged score);
- :func:`table` is the one score table; :func:`legend` says what it measures (lower is better, and
  what 0 dB is); :func:`consistency_table` gives the ANEES, coverage and NLL dB of the rows that
  report a covariance; :func:`records` gives every number of a table as rows of a CSV or JSON file;
- :func:`id_plots`, :func:`theta_plot`, :func:`nees_plot` and :func:`bar_chart` draw the figures.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from train.evaluation.engine import Paired, Row, RowStats, Scores
from train.io import atomic_write, slug
from train.runs.files import writing

__all__ = [
    "Bar", "Trace", "bar_chart", "consistency_lines", "consistency_table", "fenced", "fmt",
    "fmt_time", "id_plots", "legend", "md", "nees_figure", "nees_plot", "records", "save_figure",
    "score_table", "table", "theta_plot", "write_csv",
]  # fmt: skip

FloatArray = NDArray[np.float64]

#: Punctuation that starts or ends Markdown markup inside a line (tables, links, code).
_MARKUP = frozenset("\\`*|[]!#{}")

#: Characters written as HTML entities: no tag or entity of the text can open.
_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;", "~": "&#126;"}


#: Control characters written as their usual escapes; the others as ``\\xNN``.
_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _visible(ch: str) -> str:
    if ch in _ESCAPES:
        return _ESCAPES[ch]
    if ord(ch) < 32 or ord(ch) == 127 or ch in "\u2028\u2029\x85":
        return f"\\x{ord(ch):02x}"
    return ch


def md(text: object) -> str:
    """``text`` as one line of literal Markdown (safe in a paragraph or a table cell).

    Examples
    --------
    >>> md("ppo_0\\n## injected | x")
    'ppo_0\\\\n\\\\#\\\\# injected \\\\| x'
    >>> md("<img src=x onerror=alert(1)>")
    '&lt;img src=x onerror=alert(1)&gt;'
    """
    return "".join(
        "\\" + ch if ch in _MARKUP else _ENTITIES.get(ch) or _visible(ch) for ch in str(text)
    )


def fenced(text: object, info: str = "") -> list[str]:
    """The lines of a fenced code block holding ``text`` on one line, literally.

    Control characters are written visibly (``\\n``), so the text stays on its line; the
    fence is one backtick longer than the longest backtick run of the text, so the text
    cannot close it. Inside a code block HTML is shown, never interpreted.

    Examples
    --------
    >>> fenced("a\\n```\\n<img>")
    ['````', 'a\\\\n```\\\\n<img>', '````']
    """
    line = "".join(_visible(ch) for ch in str(text))
    longest = max((len(m) for m in re.findall(r"`+", line)), default=0)
    fence = "`" * max(3, longest + 1)
    return [fence + info, line, fence]


def fmt(v: Any, spec: str = "+.3f") -> str:
    """A number of a table: ``""`` for None, ``n/a`` for NaN, ``inf``/``-inf``, else ``spec``."""
    if v is None:
        return ""
    v = float(v)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return format(v, spec)


def fmt_interval(lo: float, hi: float) -> str:
    return f"[{fmt(lo)}, {fmt(hi)}]"


def fmt_paired(p: Paired | None, against: bool = False) -> str:
    """``Δ [low, high]`` of a paired difference (``vs <name>`` with ``against``)."""
    if p is None:
        return ""
    vs = f" vs {md(p.against)}" if against else ""
    return f"{fmt(p.delta_db)} {fmt_interval(p.ci_low_db, p.ci_high_db)}{vs}"


def fmt_time(s: float) -> str:
    """Seconds as ``ms``, ``s`` or ``min``; ``n/a`` if unknown."""
    if not math.isfinite(s):
        return "n/a"
    if s < 1:
        return f"{s * 1000:.1f} ms"
    if s < 600:
        return f"{s:.1f} s"
    return f"{s / 60:.1f} min"


def fmt_percent(v: float) -> str:
    return "" if not math.isfinite(v) else f"{100 * v:.1f} %"


def legend(scores: Scores) -> str:
    """What the table measures: its episodes, lower is better, and what 0 dB is."""
    zero = ("the clairvoyant Kalman filter, which knows each episode's unknowns" if scores.uncertain
            else "the covariance-matched Kalman filter's analytic MSE (mse_ref)")  # fmt: skip
    last = scores.seed + scores.n_episodes - 1
    steps = scores.steps
    window = f", scored over steps {steps[0]}..{steps[1] - 1} only" if steps else ""
    return (
        f"{md(scores.env_id)}: MSE in dB against mse_ref, {scores.n_episodes} episodes "
        f"(episode i is reset(seed={scores.seed} + i), seeds {scores.seed}..{last}{window}). "
        f"Lower is better; 0 dB = {zero}."
    )


#: The kind column of a Bayes bound, by the score it bounds.
_BOUND_KIND = {"mse": "bound (Bayes, of MSE dB)", "abs_mse": "bound (Bayes, of abs MSE dB)"}


def table(scores: Scores, *, times: bool = True) -> list[str]:
    """The Markdown score table of ``scores``, one line per row.

    Columns: estimator, kind, MSE dB and its 95 % CI, the paired Δ vs ``kalman`` and vs the best
    baseline; on ids with unknowns the gap closed (where defined), the gap to the Bayes bound of
    MSE dB, the absolute MSE dB and the gap to its Bayes bound; on ids with outliers the unclipped
    dB and the peak error; on Robust ids the worst l2 gain; the design or training time.
    """
    from train.config import env_info

    best = scores.best()
    mse_bound, abs_bound = scores.bound("mse"), scores.bound("abs_mse")
    robust = any("l2_gain_max" in r.summary for r in scores.rows) and (
        env_info(scores.env_id).scenario == "robust"
    )

    def peak(s: dict[str, Any]) -> str:
        if "peak_error_max" not in s:
            return ""
        return f"{fmt(s['peak_error_mean'], '.2f')} / {fmt(s['peak_error_max'], '.2f')}"

    # (header, shown, cell of a row and its stats)
    columns: list[tuple[str, bool, Callable[[Row, RowStats], str]]] = [
        ("estimator", True, lambda r, st: md(r.name)),
        ("kind", True, lambda r, st: md(_BOUND_KIND.get(r.bound_of or "", r.kind))),
        ("MSE dB", True, lambda r, st: fmt(st.mse_db)
         + (f" ({st.diverged} diverged)" if st.diverged else "")),
        ("95% CI", True, lambda r, st: fmt_interval(st.ci_low_db, st.ci_high_db)),
        ("Δ vs kalman dB (95% CI)", True,
         lambda r, st: "reference row" if r.name == "kalman" else fmt_paired(st.vs_kalman)),
        ("Δ vs best baseline dB (95% CI)", True,
         lambda r, st: "best baseline" if r is best else fmt_paired(st.vs_best, against=True)),
        ("gap closed", scores.gap_defined, lambda r, st: fmt_percent(st.gap_closed)),
        ("gap to Bayes (MSE) dB (95% CI)", mse_bound is not None,
         lambda r, st: "the bound" if r is mse_bound else fmt_paired(st.to_bound_mse)),
        ("abs MSE dB", scores.uncertain, lambda r, st: fmt(st.abs_db, "+.2f")),
        ("gap to Bayes (abs MSE) dB (95% CI)", abs_bound is not None,
         lambda r, st: "the bound" if r is abs_bound else fmt_paired(st.to_bound_abs)),
        ("unclipped dB", scores.has_outliers, lambda r, st: fmt(r.unclipped_db)),
        ("peak error (mean / max)", scores.has_outliers, lambda r, st: peak(r.summary)),
        ("l2 gain (max)", robust, lambda r, st: fmt(r.summary.get("l2_gain_max"), ".3f")),
        ("design / training time", times, lambda r, st: fmt_time(r.time_s)),
    ]  # fmt: skip
    shown = [(head, cell) for head, on, cell in columns if on]
    lines = ["| " + " | ".join(h for h, _ in shown) + " |", "|" + "---|" * len(shown)]
    for r in scores.rows:
        st = scores.stats(r)
        lines.append("| " + " | ".join(cell(r, st) for _, cell in shown) + " |")
    return lines


def consistency_lines(
    rows: Sequence[tuple[str, float, float, float, float, str, float, float, str]],
) -> list[str]:
    """The consistency table of ``(name, anees, lower, upper, se, verdict, coverage, nll_db,
    anis)`` rows.

    ANEES with its 95 % chi-square band, its 95 % interval from the independent episodes
    (``± 1.96 se``) and the verdict, the share of the steps inside the reported 95 % ellipsoids,
    the NLL dB against the reference filter, and the ANIS text of a Kalman filter (``""`` for
    other rows; :mod:`train.evaluation.consistency`); [] without rows.
    """
    if not rows:
        return []
    lines = [
        "Rows that report their error covariance `P[k|k]`: ANEES `= sum e^T P^-1 e / (N T n)` "
        "(1 when `P` is right) with its two-sided 95 % chi-square band for `N T n` degrees of "
        "freedom (the verdict: above the band overconfident, below it underconfident); the band "
        "treats the steps as independent, so beside it is the 95 % interval from the episodes "
        "alone, which holds whatever the correlation in time. Then the share of the steps "
        "inside the reported 95 % ellipsoids, the Gaussian NLL in dB against the reference "
        "filter's (0 dB; lower is better), and for the Kalman filters the ANIS: the average "
        "normalised innovation squared per sampled channel with its band and verdict, which "
        "tests the filter's model from the measurements alone.",
        "",
        "| estimator | ANEES [95 % band] | 95 % interval (episodes) | verdict "
        "| coverage of 95 % ellipsoids | NLL dB | ANIS [95 % band] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, value, lower, upper, se, verdict, cover, nll, anis in rows:  # anis: fmt_anis's
        ci = f"[{value - 1.96 * se:.3f}, {value + 1.96 * se:.3f}]" if math.isfinite(se) else "n/a"
        lines.append(f"| {md(name)} | {value:.3f} [{lower:.3f}, {upper:.3f}] | {ci} "
                     f"| {md(verdict)} | {100 * cover:.1f} % | {fmt(nll)} "
                     f"| {anis} |")  # fmt: skip
    return lines


def fmt_anis(value: float, lower: float, upper: float, verdict: str) -> str:
    """``value [lower, upper] verdict`` of an ANIS; ``""`` without one (NaN)."""
    if not math.isfinite(value):
        return ""
    return f"{value:.3f} [{lower:.3f}, {upper:.3f}] {verdict}"


def consistency_table(scores: Scores) -> list[str]:
    """:func:`consistency_lines` of the rows of ``scores`` that report ``P[k|k]``."""
    rows = []
    for r in scores.rows:
        c = r.consistency
        if c is not None:
            a = c.anees
            i = c.anis
            text = "" if i is None else fmt_anis(i.value, i.lower, i.upper, i.verdict)
            rows.append((r.name, a.value, a.lower, a.upper, a.standard_error, a.verdict,
                         c.coverage.fraction, c.nll_db, text))  # fmt: skip
    return consistency_lines(rows)


def score_table(scores: Scores) -> str:
    """The legend, the tables and each row's description, as ``obsgym score`` prints them."""
    lines = [legend(scores), "", *table(scores), ""]
    extra = consistency_table(scores)
    lines += [*extra, ""] if extra else []
    lines += [f"- {md(r.name)}: {md(r.description)}" for r in scores.rows if r.description]
    return "\n".join(lines) + "\n"


#: The columns of :func:`records` (``results.csv``, ``score.csv``).
FIELDS = (
    "env_id", "estimator", "kind", "bound_of", "form", "scored_on", "n_episodes", "seed",
    "mse_db", "ci_low_db", "ci_high_db", "mean_ratio", "median_db", "diverged",
    "delta_kalman_db", "delta_kalman_low_db", "delta_kalman_high_db",
    "best_baseline", "delta_best_db", "delta_best_low_db", "delta_best_high_db",
    "gap_closed", "bayes_mse", "to_bayes_mse_db", "to_bayes_mse_low_db", "to_bayes_mse_high_db",
    "abs_mse_db", "bayes_abs_mse", "to_bayes_abs_db", "to_bayes_abs_low_db",
    "to_bayes_abs_high_db", "unclipped_db", "l2_gain_max", "l2_gain_mean", "peak_error_mean",
    "peak_error_max", "mean_return", "time_s", "rollout_wall_s", "anees", "anees_lower",
    "anees_upper", "anees_se", "anees_verdict", "coverage", "nll_db", "anis", "anis_lower",
    "anis_upper", "anis_verdict", "description",
)  # fmt: skip


def _paired_fields(prefix: str, p: Paired | None) -> dict[str, Any]:
    vals = () if p is None else (p.delta_db, p.ci_low_db, p.ci_high_db)
    return dict(zip((f"{prefix}_db", f"{prefix}_low_db", f"{prefix}_high_db"), vals))


def records(scores: Scores) -> list[dict[str, Any]]:
    """Every number of the table of ``scores``, one dict per row (keys of :data:`FIELDS`)."""
    out = []
    for r in scores.rows:
        st = scores.stats(r)
        s = r.summary
        finite = np.isfinite(r.ratios)
        median = float(10 * np.log10(np.median(r.ratios))) if finite.any() else math.inf
        rec: dict[str, Any] = {
            "env_id": scores.env_id, "estimator": r.name, "kind": r.kind,
            "bound_of": r.bound_of or "", "form": r.form, "scored_on": r.scored_on,
            "n_episodes": scores.n_episodes, "seed": scores.seed, "mse_db": st.mse_db,
            "ci_low_db": st.ci_low_db, "ci_high_db": st.ci_high_db,
            "mean_ratio": s["mean_ratio"], "median_db": median, "diverged": st.diverged,
            **_paired_fields("delta_kalman", st.vs_kalman),
            "best_baseline": st.vs_best.against if st.vs_best else "",
            **_paired_fields("delta_best", st.vs_best),
            "gap_closed": st.gap_closed,
            "bayes_mse": st.to_bound_mse.against if st.to_bound_mse else "",
            **_paired_fields("to_bayes_mse", st.to_bound_mse),
            "abs_mse_db": st.abs_db,
            "bayes_abs_mse": st.to_bound_abs.against if st.to_bound_abs else "",
            **_paired_fields("to_bayes_abs", st.to_bound_abs),
            "unclipped_db": r.unclipped_db, "time_s": r.time_s,
            "rollout_wall_s": s.get("wall_time_s"), "description": r.description,
        }  # fmt: skip
        keys = ("l2_gain_max", "l2_gain_mean", "peak_error_mean", "peak_error_max", "mean_return")
        rec |= r.consistency.columns() if r.consistency else {}
        out.append(rec | {key: s.get(key) for key in keys})
    return out


def write_csv(path: Path, rows: Iterable[dict[str, Any]], fields: Sequence[str]) -> None:
    """One line per dict, the columns ``fields`` (missing values empty), written atomically.

    A failed write is a one-line :class:`~train.runs.files.RunWriteError` naming ``path``.
    """
    with writing(path), atomic_write(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(fields), restval="", extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)


# ------------------------------------------------------------------------ plots
_COLORS = {"agent": "tab:orange", "yours": "tab:orange", "learned": "tab:orange",
           "baseline": "tab:blue", "bound": "tab:gray"}  # fmt: skip


@dataclass(frozen=True)
class Trace:
    """One estimator on the first episode of an id: ``x``, ``x_hat`` (T, n), ``mse_ref`` (T,)."""

    name: str
    kind: str
    x: FloatArray
    x_hat: FloatArray
    mse_ref: FloatArray

    @property
    def ratio(self) -> float:
        """``sum_k ||x[k] - x_hat[k]||^2 / sum_k mse_ref[k]`` over the steps both are finite."""
        err = np.sum((self.x - self.x_hat) ** 2, axis=1)
        ok = np.isfinite(err) & np.isfinite(self.mse_ref)
        return float(np.sum(err[ok]) / np.sum(self.mse_ref[ok])) if ok.any() else math.inf


@dataclass(frozen=True)
class Bar:
    """One bar: a value (dB) and its 95 % interval (NaN: none)."""

    name: str
    kind: str
    mse_db: float
    ci_low_db: float
    ci_high_db: float


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Path) -> str:
    """Save and close ``fig`` as ``path`` (atomically); its file name.

    A failed write is a one-line :class:`~train.runs.files.RunWriteError` naming
    ``path``; no partial file is left.
    """
    plt = _plt()
    try:
        with writing(path), atomic_write(path) as tmp:
            fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path.name


def bar_chart(bars: Sequence[Bar], title: str, path: Path) -> str:
    """Horizontal bars of MSE dB with their intervals (bounds grey); returns the file name."""
    plt = _plt()
    shown = [b for b in bars if math.isfinite(b.mse_db)]
    fig, ax = plt.subplots(figsize=(9, 1.5 + 0.4 * max(len(shown), 1)))
    vals = np.array([b.mse_db for b in shown])
    lo = np.array([b.mse_db - b.ci_low_db for b in shown])
    hi = np.array([b.ci_high_db - b.mse_db for b in shown])
    err = np.vstack([np.where(np.isfinite(lo), lo, 0.0), np.where(np.isfinite(hi), hi, 0.0)])
    ax.barh(range(len(shown)), vals, xerr=err if shown else None,
            color=[_COLORS.get(b.kind, "tab:blue") for b in shown], capsize=3)  # fmt: skip
    ax.set_yticks(range(len(shown)), [b.name for b in shown], fontsize=8)
    ax.axvline(0.0, color="black", lw=0.8)
    ax.invert_yaxis()
    ax.set_xlabel("MSE dB vs mse_ref (lower is better); bars: 95% interval; grey: a bound")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def id_plots(scores: Scores, out_dir: Path) -> list[str]:
    """The figures of one id: errors on the first episode, their norms, the bar chart.

    Drawn: the agents and yours, ``kalman``, ``kalman_oracle`` and the best other baseline.
    """
    plt = _plt()
    assert scores.first_x is not None and scores.first_mse_ref is not None
    best = scores.best()
    drawn = ("kalman", "kalman_oracle")
    shown = [r for r in scores.rows if r.kind in ("agent", "yours") or r.name in drawn or r is best]
    traces = [Trace(r.name, r.kind, scores.first_x, r.first_x_hat, scores.first_mse_ref)
              for r in shown if r.first_x_hat is not None]  # fmt: skip
    base = slug(scores.env_id)
    T = min(scores.first_x.shape[0], 120)  # the first steps: a whole episode is too dense
    n = scores.first_x.shape[1]
    band = np.sqrt(scores.first_mse_ref[:T] / n)
    steps = np.arange(T)
    fig, axes = plt.subplots(len(traces), 1, figsize=(9, 1.9 * len(traces) + 0.9), sharex=True,
                             sharey=True, squeeze=False)  # fmt: skip
    errs = [t.x[:T] - t.x_hat[:T] for t in traces]
    peaks = [float(np.nanmax(np.abs(e))) if np.isfinite(e).any() else 0.0 for e in errs]
    # A shared scale, capped so that one diverging estimator does not flatten the others.
    cap = 10 * max(peaks[0], float(np.nanmax(band)) if np.isfinite(band).any() else 0.0)
    lim = 1.15 * min(max(peaks), cap) if cap > 0 else 1.0
    for ax, t, err, peak in zip(axes[:, 0], traces, errs, peaks):
        ax.fill_between(steps, -band, band, color="0.85", lw=0, label="±sqrt(mse_ref / n)")
        for i in range(n):
            ax.plot(steps, err[:, i], color=f"C{i}", lw=1.0, label=f"x{i + 1} - x_hat{i + 1}")
        ax.axhline(0.0, color="black", lw=0.6)
        ep_db = 10 * np.log10(t.ratio) if np.isfinite(t.ratio) and t.ratio > 0 else np.inf
        clipped = f" (clipped: peak {peak:.3g})" if peak > lim else ""
        ax.set_title(f"{t.name} ({t.kind}): this episode {ep_db:+.2f} dB vs mse_ref{clipped}",
                     fontsize=9, loc="left")  # fmt: skip
        ax.set_ylabel("error")
        ax.set_ylim(-lim, lim)
    axes[-1, 0].set_xlabel("step k")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.suptitle(f"{scores.env_id}: estimation error per estimator, episode seed {scores.seed}, "
                 f"first {T} steps", fontsize=10)  # fmt: skip
    fig.tight_layout()
    top = fig.subplotpars.top
    fig.subplots_adjust(top=top - 0.3 / fig.get_figheight())  # room for the legend
    fig.legend(handles, labels, loc="upper center", ncol=n + 1, fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, top + 0.2 / fig.get_figheight()))  # fmt: skip
    files = [save_figure(fig, out_dir / f"{base}_episode.png")]

    fig, ax = plt.subplots(figsize=(9, 3.2))
    for t in traces:
        style = {"color": "0.4", "ls": ":"} if t.kind == "bound" else {}
        ax.semilogy(np.linalg.norm(t.x - t.x_hat, axis=1), lw=1.0, label=t.name, **style)
    ax.semilogy(np.sqrt(scores.first_mse_ref), color="black", ls="--", lw=1.0,
                label="sqrt(mse_ref)")  # fmt: skip
    ax.set_xlabel("step k")
    ax.set_ylabel("||x - x_hat||")
    ax.set_title(f"{scores.env_id}: error norm, episode seed {scores.seed}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    files.append(save_figure(fig, out_dir / f"{base}_error.png"))
    bars = [Bar(r.name, r.kind, r.mse_db, r.summary["ci_low_db"], r.summary["ci_high_db"])
            for r in scores.rows]  # fmt: skip
    files.append(bar_chart(bars, f"{scores.env_id}: {scores.n_episodes} episodes",
                           out_dir / f"{base}_mse_db.png"))  # fmt: skip
    if scores.uncertain:
        files.append(theta_plot(scores, out_dir))
    nees = nees_plot(scores, out_dir / f"{base}_nees.png")
    return files + ([nees] if nees else [])


def nees_figure(
    curves: Sequence[tuple[str, str, FloatArray]], title: str, path: Path, k0: int = 0
) -> str | None:
    """The average NEES per state against ``k`` of each ``(name, kind, curve)``, with its band.

    ``curve`` has shape ``(3, T)``: step ``k``'s ``sum_i e_ik^T P_ik^-1 e_ik / (N n)`` over the
    episodes, and its two-sided 95 % chi-square band (``N n`` degrees of freedom), drawn grey.
    ``k0`` is the first step shown. Returns the file name, or None without curves.
    """
    if not curves:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.6))
    k = np.arange(curves[0][2].shape[1]) + k0
    ax.fill_between(k, curves[0][2][1], curves[0][2][2], color="0.85", lw=0, label="95 % band")
    for i, (name, kind, curve) in enumerate(curves):
        style = {"color": "0.3", "ls": ":"} if kind == "bound" else {"color": f"C{i % 10}"}
        ax.semilogy(k, curve[0], lw=1.0, label=name, **style)
    ax.axhline(1.0, color="black", lw=0.6)
    ax.set_xlabel("step k")
    ax.set_ylabel("average NEES per state")
    ax.set_title(f"{title} (1 = consistent; above the band: overconfident)", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return save_figure(fig, path)


def nees_plot(scores: Scores, path: Path) -> str | None:
    """:func:`nees_figure` of the rows of ``scores`` that report ``P[k|k]``."""
    curves = [(r.name, r.kind, r.consistency.nees_curve) for r in scores.rows
              if r.consistency is not None]  # fmt: skip
    title = f"{scores.env_id}: NEES over {scores.n_episodes} episodes"
    return nees_figure(curves, title, path, scores.steps[0] if scores.steps else 0)


def _coordinates(scores: Scores) -> list[tuple[str, FloatArray]]:
    """What MSE is plotted against: each theta coordinate, or a random plant's spectral radius."""
    from obsgym.uncertain import RandomPlantPrior

    prior, theta = scores.scenario.prior, scores.theta
    assert theta is not None
    if isinstance(prior, RandomPlantPrior):
        A = prior.split(theta)[0]
        return [("spectral radius of A", np.abs(np.linalg.eigvals(A)).max(axis=1))]
    return [(name, theta[:, j]) for j, name in enumerate(prior.theta_names if prior else ())]


def theta_plot(scores: Scores, out_dir: Path, n_bins: int = 8) -> str:
    """Each row's MSE dB in equal-count bins of each unknown; returns the file name."""
    plt = _plt()
    coords = _coordinates(scores)
    n_bins = max(1, min(n_bins, scores.n_episodes))  # no empty bin with few episodes
    fig, axes = plt.subplots(1, max(len(coords), 1), figsize=(5.5 * max(len(coords), 1), 4),
                             squeeze=False)  # fmt: skip
    for ax, (label, values) in zip(axes[0], coords):
        edges = np.quantile(values, np.linspace(0, 1, n_bins + 1))
        idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, n_bins - 1)
        centres = np.array([values[idx == b].mean() for b in range(n_bins)])
        for r in scores.rows:
            finite = np.isfinite(r.ratios)
            db = [10 * np.log10(r.ratios[(idx == b) & finite].mean())
                  if ((idx == b) & finite).any() else np.nan for b in range(n_bins)]  # fmt: skip
            style: dict[str, Any] = {"linestyle": "--", "color": "k"} if r.kind == "bound" else {}
            ax.plot(centres, db, marker="o", label=r.name, **style)
        ax.set_xlabel(f"{label} (binned, {n_bins} equal-count bins)")
        ax.set_ylabel("MSE dB vs clairvoyant (lower is better)")
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    over = f", steps {scores.steps[0]}..{scores.steps[1] - 1}" if scores.steps else ""
    fig.suptitle(f"{scores.env_id}: MSE against theta{over}")
    fig.tight_layout()
    window = f"_steps{scores.steps[0]}-{scores.steps[1] - 1}" if scores.steps else ""
    return save_figure(fig, out_dir / f"theta_{scores.env_id.split('/')[-1]}{window}.png")
