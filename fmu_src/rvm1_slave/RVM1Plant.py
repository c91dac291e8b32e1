"""pythonfmu entry script of the RV-M1 plant FMU; the slave is ``rvm1_plant_slave.RVM1Plant``.

pythonfmu 0.7.0's binary, at every ``fmi2Instantiate``, imports this module, runs its code
again into a fresh local namespace, takes the classes derived from ``Fmi2Slave`` found
there, and then releases one reference to this module's globals that it never took. The
file is therefore kept to what survives that:

* it defines no class or function (each instantiation would leak a copy of it, about
  50 KB); the slave class comes from :mod:`rvm1_plant_slave`, imported once per process;
* each run adds the one reference to the globals that pythonfmu will release, so the
  module's namespace is not freed under it (a crash at the next instantiation, or at
  interpreter exit).
"""

import ctypes as _ctypes

_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))

from rvm1_plant_slave import RVM1Plant  # noqa: E402,F401  (the class pythonfmu instantiates)
