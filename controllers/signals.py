"""Named signal groups and the vectors laid out from them: the one table of every index.

A :class:`Layout` is an ordered vector of signal groups (``q_ref``, ``q``, ``G`` ...),
each of a few entries named ``group[i]`` (i = 1..). Code addresses the vector by group
name (``layout.find("q")`` -> ``slice(10, 15)``), as python-control's
``find_inputs`` looks signals up by name, never by bare offsets. The layouts:

* :data:`INPUTS` - the runner's controller input vector (30 entries): the groups of
  :data:`SIGNALS` in order; a controller's own input vector is the layout of the groups
  it reads (:func:`controller_inputs`).
* :data:`PLANT_OUTPUTS` - the plant outputs the runner reads every step (21 entries).
"""

from __future__ import annotations

from rvm1.fmu_interface import vrs
from rvm1.parameters import N_JOINTS

__all__ = ["N", "Layout", "SIGNALS", "REQUIRED_INPUTS", "TAU", "INPUTS", "LAYOUT",
           "PLANT_OUTPUTS", "controller_inputs",
           "signal_names"]

#: Joints of the arm (rvm1.parameters.N_JOINTS).
N = N_JOINTS


def signal_names(prefix: str, n: int = N) -> list:
    """``[prefix[1], ..., prefix[n]]``."""
    return [f"{prefix}[{i + 1}]" for i in range(n)]


class Layout:
    """An ordered vector of named signal groups.

    Parameters
    ----------
    groups : dict[str, int]
        Group name -> number of entries, in vector order.

    Attributes
    ----------
    names : tuple of str
        Every entry's signal name (``group[i]``), in order.
    """

    def __init__(self, groups: dict):
        self.groups = dict(groups)
        self.names = tuple(name for g, n in self.groups.items() for name in signal_names(g, n))
        self._slices, start = {}, 0
        for g, n in self.groups.items():
            self._slices[g] = slice(start, start + n)
            start += n
        self._index = {name: i for i, name in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, group) -> bool:
        return group in self.groups

    def find(self, *groups: str) -> slice:
        """The slice of one group, or of several groups that are adjacent in this order.

        Raises
        ------
        KeyError
            A group not in the layout (the message lists the layout's groups).
        ValueError
            Groups that do not form one contiguous run in the given order.
        """
        missing = [g for g in groups if g not in self.groups]
        if missing or not groups:
            raise KeyError(f"signal group(s) {missing or '()'} not in the layout "
                           f"({', '.join(self.groups)})")
        parts = [self._slices[g] for g in groups]
        for a, b in zip(parts, parts[1:]):
            if a.stop != b.start:
                raise ValueError(f"signal groups {groups} are not adjacent in the layout "
                                 f"({', '.join(self.groups)})")
        return slice(parts[0].start, parts[-1].stop)

    def index(self, name: str) -> int:
        """Position of one signal (``"qd[3]"``) in the vector."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"signal {name!r} not in the layout ({', '.join(self.groups)})") from None


#: Signal groups a controller may read, in the runner's input-vector order.
SIGNALS = {key: signal_names(key) for key in ("q_ref", "qd_ref", "q", "qd", "qdd_ref", "G")}
#: Input groups of the common interface; ``qdd_ref`` and ``G`` are optional extras.
REQUIRED_INPUTS = ("q_ref", "qd_ref", "q", "qd")
#: Output names of every controller [N·m].
TAU = signal_names("tau")

#: The runner's controller input vector.
INPUTS = Layout({key: N for key in SIGNALS})
#: Its signal names, in order (30 entries).
LAYOUT = INPUTS.names
#: Plant outputs read every step, in this order: q, qd [rad, rad/s], tool point p [m],
#: tool roll-pitch-yaw rpy [rad], gravity torque G [N·m] (sizes from the FMU's variables).
PLANT_OUTPUTS = Layout({g: len(vrs(g)) for g in ("q", "qd", "p", "rpy", "G")})


def controller_inputs(groups) -> Layout:
    """The input layout of a controller reading ``groups`` (names of :data:`SIGNALS`)."""
    return Layout({g: len(SIGNALS[g]) for g in groups})
