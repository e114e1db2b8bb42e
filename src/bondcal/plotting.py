"""What every module that draws figures shares: the SVG of a figure with many markers stays small.

A figure of a large study has a marker per run: the surrogate's regression panels pool every
training run of both responses four times over, the convergence plot has a dot per run. An SVG
writes each marker as an element of its own: 83,521 factorial runs made a 36 MB ``regression.svg``
(and a 12 MB ``convergence.svg``), most of the report's drawing time, and a page a browser opens
slowly. :func:`rasterize_dense` marks the lines with markers and the collections (scatters) of an
axes that holds more than :data:`MAX_VECTOR_POINTS` of their points *rasterized*: in an SVG (or
PDF) they are drawn as one embedded image at the figure's resolution, while the axes, the text and
the plain lines (a force-travel curve) stay vectors; a PNG is drawn as before. Every point is
still drawn.
"""

from __future__ import annotations

from typing import Any

#: Markers of one axes above which its marker lines and collections are drawn as an image in an SVG.
MAX_VECTOR_POINTS = 5000


def rasterize_dense(fig: Any) -> Any:
    """Mark the lines with markers and the collections (scatters) of each axes of ``fig`` (a
    matplotlib Figure) rasterized where they hold more than :data:`MAX_VECTOR_POINTS` points
    together; return ``fig``."""
    for ax in fig.axes:
        dense = [ln for ln in ax.get_lines() if ln.get_marker() not in (None, "None", "none", "", " ")]
        dense += list(ax.collections)
        if sum(len(a.get_xydata() if hasattr(a, "get_xydata") else a.get_offsets()) for a in dense) > MAX_VECTOR_POINTS:
            for artist in dense:
                artist.set_rasterized(True)
    return fig
