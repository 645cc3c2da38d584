"""The online ARI curve of a replay: as a small terminal plot, and as a PNG."""

from __future__ import annotations

import math
from pathlib import Path

from streamosr.errors import UserError

__all__ = ["save_plot", "text_plot"]


def text_plot(x: list[float], y: list[float], *, width: int = 64, height: int = 12,
              title: str = "") -> str:
    """A small terminal line plot of ``y`` against ``x`` (NaN points skipped).

    >>> print(text_plot([1, 2, 3, 4], [0.0, 0.5, 1.0, 1.0], width=8, height=3))
      1.00 |     * *
      0.50 |  *
      0.00 |*
           +--------
            1      4
    """
    pts = [(a, b) for a, b in zip(x, y) if not (math.isnan(b) or math.isnan(a))]
    if not pts:
        return f"{title}\n(no points)" if title else "(no points)"
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    x0, x1 = min(xs), max(xs)
    y0, y1 = min(0.0, min(ys)), max(1.0, max(ys))
    grid = [[" "] * width for _ in range(height)]
    for a, b in pts:
        col = 0 if x1 == x0 else round((a - x0) / (x1 - x0) * (width - 1))
        row = 0 if y1 == y0 else round((b - y0) / (y1 - y0) * (height - 1))
        grid[height - 1 - row][col] = "*"
    lines = [title] if title else []
    for i, row in enumerate(grid):
        level = y1 - (y1 - y0) * i / (height - 1) if height > 1 else y1
        label = f"{level:6.2f}" if i in (0, height - 1) or i == (height - 1) // 2 else " " * 6
        lines.append(f"{label} |{''.join(row).rstrip()}")
    lines.append(" " * 7 + "+" + "-" * width)
    lo, hi = f"{x0:g}", f"{x1:g}"
    lines.append(" " * 8 + lo + " " * max(1, width - len(lo) - len(hi)) + hi)
    return "\n".join(lines)


def save_plot(curve: dict[str, list[float]], path: str | Path, *, title: str = "") -> None:
    """The ARI curve as a PNG (matplotlib, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ax.plot(curve["n"], curve["ari"], lw=1.5)
    ax.set_xlabel("number of testing samples fed")
    ax.set_ylabel("ARI (samples routed to the clusterer)")
    ax.set_ylim(min(0.0, min((v for v in curve["ari"] if v == v), default=0.0)) - 0.02, 1.02)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp.png")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(tmp)
        tmp.replace(p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"{p}: cannot write the plot ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
