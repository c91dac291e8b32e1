"""What the views of a results folder share: the runs' colours (a run has the same colour in
the figures, the replay and the browser report), the views' file names and the browser
report's static files."""

from importlib import resources

__all__ = ["ANIMATION_NAME", "PAGE_NAME", "COLOURS", "asset", "run_colour"]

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
