"""Small self-contained SVG charts for the demo report (no plotting library needed): line
charts, bar charts, and points with covariance ellipses."""

from __future__ import annotations

from html import escape

import numpy as np

PALETTE = ["#222222", "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
           "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"]


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not np.isfinite(lo) or not np.isfinite(hi) or hi <= lo:
        return [lo]
    step = 10 ** np.floor(np.log10((hi - lo) / n))
    for m in (1, 2, 5, 10):
        if (hi - lo) / (step * m) <= n:
            step *= m
            break
    return [float(v) for v in np.arange(np.ceil(lo / step) * step, hi + 1e-9 * step, step)]


class _Axes:
    def __init__(self, w, h, xlim, ylim, left=56, right=12, top=28, bottom=38):
        self.w, self.h = w, h
        self.x0, self.x1, self.y0, self.y1 = left, w - right, top, h - bottom
        self.xlim, self.ylim = xlim, ylim
        self.parts: list[str] = []

    def X(self, x):
        a, b = self.xlim
        return self.x0 + (np.asarray(x, float) - a) / ((b - a) or 1) * (self.x1 - self.x0)

    def Y(self, y):
        a, b = self.ylim
        return self.y1 - (np.asarray(y, float) - a) / ((b - a) or 1) * (self.y1 - self.y0)

    def frame(self, title, xlabel, ylabel, xticks=True):
        p = self.parts
        p.append(f'<rect x="{self.x0}" y="{self.y0}" width="{self.x1 - self.x0}" '
                 f'height="{self.y1 - self.y0}" fill="white" stroke="#999"/>')
        for v in _ticks(*self.ylim):
            y = self.Y(v)
            p.append(f'<line x1="{self.x0}" x2="{self.x1}" y1="{y:.1f}" y2="{y:.1f}" '
                     'stroke="#e5e5e5"/>')
            p.append(f'<text x="{self.x0 - 4}" y="{y + 3:.1f}" text-anchor="end">{v:g}</text>')
        if xticks:
            for v in _ticks(*self.xlim):
                x = self.X(v)
                p.append(f'<text x="{x:.1f}" y="{self.y1 + 14}" text-anchor="middle">{v:g}'
                         '</text>')
        p.append(f'<text x="{(self.x0 + self.x1) / 2}" y="{self.h - 6}" '
                 f'text-anchor="middle">{escape(xlabel)}</text>')
        p.append(f'<text x="12" y="{(self.y0 + self.y1) / 2}" text-anchor="middle" '
                 f'transform="rotate(-90 12 {(self.y0 + self.y1) / 2})">{escape(ylabel)}</text>')
        p.append(f'<text x="{self.x0}" y="16" font-weight="bold">{escape(title)}</text>')

    def svg(self) -> str:
        return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.w}" height="{self.h}" '
                f'viewBox="0 0 {self.w} {self.h}" font-family="sans-serif" font-size="11">'
                + "".join(self.parts) + "</svg>")


LEGEND_W = 250       # px right of the plot kept for the legend


def _legend(ax: _Axes, names, colors, dashes=None) -> None:
    """The legend in the margin right of the plot (see ``LEGEND_W``)."""
    x, y = ax.x1 + 10, ax.y0 + 10
    for k, (n, c) in enumerate(zip(names, colors)):
        yy = y + 15 * k
        dash = f' stroke-dasharray="{dashes[k]}"' if dashes and dashes[k] else ""
        ax.parts.append(f'<line x1="{x}" x2="{x + 22}" y1="{yy - 4}" y2="{yy - 4}" '
                        f'stroke="{c}" stroke-width="{2.6 if dashes else 6}"{dash}/>')
        label = n if len(n) <= 38 else n[:37] + "."
        ax.parts.append(f'<text x="{x + 27}" y="{yy}" font-size="10">{escape(label)}</text>')


def line_chart(x, series: dict[str, np.ndarray], *, title: str, xlabel: str, ylabel: str,
               w: int = 900, h: int = 260, marks: list[tuple[float, str]] | None = None) -> str:
    """Lines over ``x``; the first series drawn thick (the ground truth). ``marks``: (x, label)
    written along the top (e.g. phonemes)."""
    ys = np.concatenate([np.asarray(v, float).ravel() for v in series.values()])
    lo, hi = float(np.nanmin(ys)), float(np.nanmax(ys))
    pad = 0.08 * (hi - lo or 1)
    ax = _Axes(w, h, (float(np.min(x)), float(np.max(x))), (lo - pad, hi + pad), top=34,
               right=12 + (LEGEND_W if len(series) > 1 else 0))
    ax.frame(title, xlabel, ylabel)
    dashes = [None, None, "6 3", "2 3", "8 3 2 3"]
    colors = PALETTE
    for k, y in enumerate(series.values()):
        pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(ax.X(x), ax.Y(y)))
        dash = f' stroke-dasharray="{dashes[k % len(dashes)]}"' if dashes[k % len(dashes)] else ""
        ax.parts.append(f'<polyline fill="none" stroke="{colors[k]}" stroke-width='
                        f'"{2.6 if k == 0 else 1.6}" points="{pts}"{dash}/>')
    for t, lab in marks or []:
        ax.parts.append(f'<text x="{float(ax.X(t)):.1f}" y="{ax.y0 - 4}" text-anchor="middle" '
                        f'font-size="9" fill="#555">{escape(lab)}</text>')
    if len(series) > 1:
        _legend(ax, list(series), colors, [dashes[k % len(dashes)] for k in range(len(series))])
    return ax.svg()


def bar_chart(groups: list[str], series: dict[str, list[float]], *, title: str, ylabel: str,
              w: int = 820, h: int = 280) -> str:
    """Grouped vertical bars: one group per label, one bar per series."""
    vals = np.array([v for v in series.values()], dtype=float)
    hi = float(np.nanmax(vals)) if vals.size else 1.0
    ax = _Axes(w, h, (0, len(groups)), (0, hi * 1.15 or 1), bottom=48, right=12 + LEGEND_W)
    ax.frame(title, "", ylabel, xticks=False)
    nb = len(series)
    bw = 0.8 / max(nb, 1)
    for g, label in enumerate(groups):
        for k, (_name, v) in enumerate(series.items()):
            if not np.isfinite(v[g]):
                continue
            x0 = float(ax.X(g + 0.1 + k * bw))
            x1 = float(ax.X(g + 0.1 + (k + 1) * bw))
            y = float(ax.Y(v[g]))
            ax.parts.append(f'<rect x="{x0:.1f}" y="{y:.1f}" width="{x1 - x0 - 1:.1f}" '
                            f'height="{ax.y1 - y:.1f}" fill="{PALETTE[k + 1]}"/>')
        ax.parts.append(f'<text x="{float(ax.X(g + 0.5)):.1f}" y="{ax.y1 + 14}" '
                        f'text-anchor="middle" font-size="10">{escape(label)}</text>')
    _legend(ax, list(series), PALETTE[1:])
    return ax.svg()


def ellipse_chart(points: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]],
                  highlight: str, *, title: str, xlabel: str, ylabel: str,
                  w: int = 560, h: int = 420) -> str:
    """Viseme points in two coordinates: ``points[viseme][who] = (mean (2,), cov (2, 2))``; one
    colour per viseme, the ``highlight`` person's (the new face's) drawn bold with its 1-SD
    ellipse, the others as small dots."""
    allp = np.array([m for v in points.values() for m, _ in v.values()])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.15 * (hi - lo + 1e-9)
    ax = _Axes(w, h, (lo[0] - pad[0], hi[0] + pad[0]), (lo[1] - pad[1], hi[1] + pad[1]))
    ax.frame(title, xlabel, ylabel)
    ang = np.linspace(0, 2 * np.pi, 48)
    for k, (vname, who) in enumerate(points.items()):
        c = PALETTE[1 + k % (len(PALETTE) - 1)]
        for person, (m, cov) in who.items():
            if person == highlight:
                vals, vecs = np.linalg.eigh(np.asarray(cov, float))
                r = vecs @ np.diag(np.sqrt(np.clip(vals, 0, None)))
                e = m[None] + (r @ np.stack([np.cos(ang), np.sin(ang)])).T
                pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(ax.X(e[:, 0]), ax.Y(e[:, 1])))
                ax.parts.append(f'<polygon points="{pts}" fill="{c}" fill-opacity="0.15" '
                                f'stroke="{c}" stroke-width="1.5"/>')
                ax.parts.append(f'<circle cx="{float(ax.X(m[0])):.1f}" cy="{float(ax.Y(m[1])):.1f}"'
                                f' r="4" fill="{c}" stroke="black"/>')
                ax.parts.append(f'<text x="{float(ax.X(m[0])) + 6:.1f}" '
                                f'y="{float(ax.Y(m[1])) - 5:.1f}" font-size="10" fill="{c}">'
                                f'{escape(vname)}</text>')
            else:
                ax.parts.append(f'<circle cx="{float(ax.X(m[0])):.1f}" cy="{float(ax.Y(m[1])):.1f}"'
                                f' r="2" fill="{c}" fill-opacity="0.6"/>')
    return ax.svg()
