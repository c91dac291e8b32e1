"""A scenario's runs as standard artifacts other FMI tools import (docs/export.md).

:mod:`.export` (``rvm1 export``) writes per run the closed-loop FMU and the SSPs; the
component FMUs (reference, controller, plant, closed loop) come from :mod:`.components`,
the SSP archives from :mod:`.ssp`; :mod:`.cli` is the command line.
"""
