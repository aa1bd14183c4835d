"""DC drives with current and voltage limits (``docs/modelling.md`` §5).

Per joint, with the armature inductance neglected (electrical time constant of about 1 ms,
well below the mechanical ones):

    i_cmd = tau_cmd / (G Km)        current the controller asks for [A]
    i_1 = clip(i_cmd, +-i_max)      the amplifier's current limit
    V = R i_1 + Km G qd             armature voltage with back-EMF (Kb = Km in SI) [V]
    V_s = clip(V, +-V_max)          the supply
    i = clip((V_s - Km G qd) / R, +-i_max)
    tau = G Km i                    the torque actually delivered [N m]

A joint is saturated when a clip was active; :func:`drive_output` says which, as a code per
joint: CURRENT (the amplifier's current limit), VOLTAGE (the supply), or both (their sum).
"""

from __future__ import annotations

from numba import njit

#: Saturation codes per joint and sample (bits): none, the current limit, the voltage limit.
NONE, CURRENT, VOLTAGE = 0, 1, 2


@njit(cache=True)
def drive_output(drives, gear, limits_on, tau_cmd, qd, out):
    """Turn commanded joint torques into delivered ones; fills ``out``.

    Args:
        drives: (4, n) rows Km [N m/A], R [ohm], i_max [A], V_max [V].
        gear: (n,) gear ratios.
        limits_on: if False the drive is ideal (``tau = tau_cmd``), V and i are still reported.
        tau_cmd, qd: commanded torque [N m] and joint speed [rad/s].
        out: :class:`varigain.bundles.DriveOutput`, filled per joint: the delivered torque
            [N m], the armature voltage [V] and current [A], and the saturation code
            (unsigned integers: CURRENT | VOLTAGE bits of the active clips).
    """
    tau, volts, amps, saturated = out
    for j in range(tau_cmd.shape[0]):
        km = drives[0, j]
        res = drives[1, j]
        imax = drives[2, j]
        vmax = drives[3, j]
        G = gear[j]
        emf = km * G * qd[j]
        i_cmd = tau_cmd[j] / (G * km)
        if not limits_on:
            amps[j] = i_cmd
            volts[j] = res * i_cmd + emf
            tau[j] = tau_cmd[j]
            saturated[j] = NONE
            continue
        i1 = min(max(i_cmd, -imax), imax)
        v = res * i1 + emf
        vs = min(max(v, -vmax), vmax)
        i_v = (vs - emf) / res
        i = min(max(i_v, -imax), imax)
        amps[j] = i
        volts[j] = res * i + emf
        tau[j] = G * km * i
        saturated[j] = (CURRENT if i1 != i_cmd or i != i_v else NONE) | (
            VOLTAGE if vs != v else NONE
        )
