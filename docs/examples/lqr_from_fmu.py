"""An LQR for the RV-M1 designed from the native plant FMU's Jacobians alone (docs/model_exchange.md).

No Python model of the arm is used: the FMU (model exchange) gives the gravity torque
G(q0) that holds the pose, and its exact directional derivatives give the linearisation
(A, B) there; python-control designs the LQR state feedback on it.

    python docs/examples/lqr_from_fmu.py [path/to/RVM1Plant_native_fmi2.fmu]

Without an argument it builds the cad plant FMU into a temporary folder. Prints the
equilibrium torque, the open-loop and closed-loop eigenvalues [1/s] and the gain K.
"""

import sys
import tempfile

import control as ct
import numpy as np

from rvm1.fmu_linearize import ModelExchange, linearize
from rvm1.native_build import build_native_fmu


def design(fmu):
    """LQR gain at a pose held against gravity; returns (K, open-loop, closed-loop eigenvalues)."""
    q0 = np.radians([30.0, 45.0, -60.0, -30.0, 10.0])      # a pose in the workspace [rad]
    x0 = np.concatenate([q0, np.zeros(5)])
    with ModelExchange(fmu) as me:
        me.set_point(x0, np.zeros(5))
        u0 = me.values([f"G[{i}]" for i in range(1, 6)])    # tau = G(q0) holds the pose
        me.set_point(x0, u0)
        assert np.max(np.abs(me.derivatives())) < 1e-9, "not an equilibrium"
    plant = linearize(fmu, x0, u0, outputs=("q",))
    Q = np.diag([100.0] * 5 + [1.0] * 5)     # weights on q [1/rad2] and qd [s2/rad2]
    R = np.eye(5)                            # weight on tau [1/(N.m)2]
    K, _, closed = ct.lqr(plant.A, plant.B, Q, R)
    print("equilibrium torque G(q0) [N.m]:", np.array2string(u0, precision=4))
    print("open-loop eigenvalues [1/s]:", np.array2string(np.sort_complex(np.linalg.eigvals(plant.A)), precision=3))
    print("closed-loop eigenvalues [1/s]:", np.array2string(np.sort_complex(closed), precision=3))
    print("K [N.m/rad | N.m.s/rad]:\n", np.array2string(K, precision=3))
    return K, np.linalg.eigvals(plant.A), closed


if __name__ == "__main__":
    if len(sys.argv) > 1:
        design(sys.argv[1])
    else:
        with tempfile.TemporaryDirectory() as tmp:
            design(build_native_fmu("cad", tmp, 2))
