"""What the views of a results folder share: the runs' colours (a run has the same colour in
the figures, the replay and the browser report), the views' file names and the browser
report's static files, and which samples a drawn line needs."""

from importlib import resources

import numpy as np

__all__ = ["ANIMATION_NAME", "PAGE_NAME", "COLOURS", "asset", "run_colour", "envelope"]

#: The replay (rvm1.scenarios.reports.replay) and the browser report (rvm1.scenarios.reports.page).
ANIMATION_NAME = "replay.gif"
PAGE_NAME = "index.html"

#: Colours of the first runs, in order: matplotlib's default cycle (tab10) without its grey,
#: which the grey reference would hide.
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#bcbd22", "#17becf")
_GOLDEN_ANGLE = 137.50776405003785     # [deg]: successive hues as far apart as they can be


def run_colour(k: int) -> str:
    """Colour of the ``k``-th run (0-based): :data:`COLOURS`, then hues a golden angle
    apart at three lightnesses, so that no two runs of a scenario share a colour."""
    if k < len(COLOURS):
        return COLOURS[k]
    import colorsys
    j = k - len(COLOURS)
    # start hue and lightnesses chosen to stay far from COLOURS (>= 60 of 255 apart in RGB
    # over the first 20 runs)
    hue = (j * _GOLDEN_ANGLE / 360.0 + 0.62) % 1.0
    r, g, b = colorsys.hls_to_rgb(hue, (0.30, 0.50, 0.70)[j % 3], 1.0)
    return "#" + "".join(f"{round(c * 255):02x}" for c in (r, g, b))


def asset(name: str) -> str:
    """Text of a static file of the browser report (package data beside this module:
    ``page.css``, ``loader.js``, ``live.js``)."""
    return (resources.files(__package__) / name).read_text(encoding="utf-8")


def envelope(values, columns: int) -> np.ndarray | slice:
    """Samples of a line over evenly spaced times that draw it as all of them do on an axis
    ``columns`` pixels wide: in each of ``columns`` runs of consecutive samples, the first,
    the lowest, the highest and the last, in time order (every sample where there are fewer
    than 8 a column: ``slice(None)``).

    A pixel column shows a run of samples as the span from its lowest to its highest; the
    first and last join it to its neighbours. A 15 s run has 150 001 samples for an axis
    of about 770 pixels: drawing 3 000 of them gives the same figure for a twentieth of
    matplotlib's time and memory per line.

    Parameters
    ----------
    values : ndarray, shape (K,)
    columns : int
        Pixel columns of the axis the line spans.

    Returns
    -------
    ndarray of int (sorted sample indices) or slice
    """
    values = np.asarray(values)
    per = len(values) // max(1, columns)
    if per < 8:
        return slice(None)
    bins = len(values) // per
    body = values[:bins * per].reshape(bins, per)
    start = np.arange(bins) * per
    rest = np.arange(bins * per, len(values))
    return np.unique(np.concatenate([start, start + body.argmin(axis=1),
                                     start + body.argmax(axis=1), start + per - 1, rest]))
