"""The Result of a simulation: plain arrays, one row per control sample, SI units."""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from varigain.control import law
from varigain.errors import ResultFileError
from varigain.plant.drives import CURRENT, VOLTAGE

#: Array fields, their units, and their meaning (the npz and CSV use these names).
ARRAYS: dict[str, tuple[str, str]] = {
    "t": ("s", "sample time"),
    "q": ("rad", "joint positions"),
    "qd": ("rad/s", "joint velocities"),
    "x": ("m", "end-effector position"),
    "xdot": ("m/s", "end-effector velocity J qd"),
    "x_des": ("m", "desired trajectory x_d"),
    "xd_des": ("m/s", "desired velocity"),
    "xdd_des": ("m/s^2", "desired acceleration"),
    "x_ref": ("m", "modified reference x_o = x_d - x_a"),
    "xd_ref": ("m/s", "modified reference velocity"),
    "xdd_ref": ("m/s^2", "modified reference acceleration"),
    "x_adj": ("m", "impedance adjustment x_a, eq. (5)"),
    "error": ("m", "x tilde = x_o - x"),
    "error_dot": ("m/s", "rate of x tilde"),
    "accel_cmd": ("m/s^2", "commanded acceleration a, eq. (6)"),
    "kp": ("1/s^2", "proportional gains K_p (diagonal)"),
    "kv": ("1/s", "derivative gains K_v (diagonal)"),
    "kmax": ("m/s^2", "the drives law's k_max(t) (a_max = 'drives'; 0 for other laws)"),
    "room": ("m/s^2", "the drives law's room w s* around xdd_o - d^ (0 for other laws)"),
    "disturbance": ("m/s^2", "the drives law's estimate d^ of xdd - a (0 without observer)"),
    "time_lost": ("s", "the time the drives law's governor took off the reference's clock"),
    "force": ("N", "contact force f_m the tool exerts (the plant's, true)"),
    "force_sensed": ("N", "the force sensor's reading of f_m, what the controller used"),
    "tau_cmd": ("N m", "commanded joint torque"),
    "tau": ("N m", "delivered joint torque"),
    "voltage": ("V", "armature voltage"),
    "current": ("A", "armature current"),
    "saturation": ("-", "drive limits active: 0 none, 1 current, 2 voltage, 3 both"),
    "lyapunov": ("m^2/s^2", "Lyapunov function V of eq. (15)"),
}
_CART = {
    "x": law.X,
    "xdot": law.XDOT,
    "x_ref": law.XO,
    "xd_ref": law.XDO,
    "xdd_ref": law.XDDO,
    "x_adj": law.XA,
    "error": law.E,
    "error_dot": law.ED,
    "accel_cmd": law.ACC,
    "kp": law.KP,
    "kv": law.KV,
    "kmax": law.KMAX,
    "room": law.ROOM,
    "disturbance": law.DHAT,
    "time_lost": law.LAG,
    "force_sensed": law.FS,
}


@dataclass(frozen=True)
class Result:
    """One run. Arrays have one row per control sample (see :data:`ARRAYS` for units).

    Attributes:
        controller: the controller's name.
        wall_time: seconds the compiled loop ran.
        complete: False if the run stopped before its horizon.
        message: why it stopped early ("" when complete).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    x_des: np.ndarray
    xd_des: np.ndarray
    xdd_des: np.ndarray
    x_ref: np.ndarray
    xd_ref: np.ndarray
    xdd_ref: np.ndarray
    x_adj: np.ndarray
    error: np.ndarray
    error_dot: np.ndarray
    accel_cmd: np.ndarray
    kp: np.ndarray
    kv: np.ndarray
    kmax: np.ndarray
    room: np.ndarray
    disturbance: np.ndarray
    time_lost: np.ndarray
    force: np.ndarray
    force_sensed: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    voltage: np.ndarray
    current: np.ndarray
    saturation: np.ndarray
    lyapunov: np.ndarray
    controller: str
    wall_time: float
    complete: bool = True
    message: str = ""

    @classmethod
    def from_loop(
        cls,
        out: dict[str, np.ndarray],
        count: int,
        controller: str,
        wall_time: float,
        complete: bool,
        message: str,
    ) -> Result:
        """Assemble from the loop's buffers, keeping the first ``count`` samples.

        The fields are views of the buffers, not copies: copying 11 MB per 20 s run cost a
        quarter of the loop's own time. The Cartesian rows are strided views of one array.
        """
        arrays: dict[str, Any] = {name: out["cart"][:count, row] for name, row in _CART.items()}
        for i, name in enumerate(("x_des", "xd_des", "xdd_des")):
            arrays[name] = out["des"][:count, i]
        for name in ("t", "q", "qd", "force", "tau_cmd", "tau", "voltage", "current"):
            arrays[name] = out[name][:count]
        arrays["saturation"] = out["saturation"][:count]
        arrays["lyapunov"] = out["lyapunov"][:count]
        return cls(
            **arrays,
            controller=controller,
            wall_time=wall_time,
            complete=complete,
            message=message,
        )

    @property
    def saturated(self) -> np.ndarray:
        """Per sample and joint: a drive limit (current or voltage) was active."""
        return self.saturation != 0

    @property
    def current_limited(self) -> np.ndarray:
        """Per sample and joint: the current limit was active."""
        return (self.saturation & CURRENT) != 0

    @property
    def voltage_limited(self) -> np.ndarray:
        """Per sample and joint: the voltage limit was active."""
        return (self.saturation & VOLTAGE) != 0

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        return float(self.t[-1] - self.t[0]) if len(self.t) > 1 else 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration / self.wall_time if self.wall_time > 0 else float("inf")

    def save(self, path: str | Path | BinaryIO) -> None:
        """Write every array and the metadata to one ``.npz`` file.

        Args:
            path: the file, or a binary file object open for writing.
        """
        meta = {
            "controller": self.controller,
            "wall_time": self.wall_time,
            "complete": self.complete,
            "message": self.message,
            "units": {k: v[0] for k, v in ARRAYS.items()},
        }
        arrays = {name: getattr(self, name) for name in ARRAYS}
        if not isinstance(path, str | Path):
            np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
            return
        with open(path, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Result:
        """Read a file written by :meth:`save`.

        Raises:
            ResultFileError: the file cannot be read, is not an npz archive (empty, truncated
                or something else), or is not a varigain Result (arrays or metadata missing,
                or of inconsistent lengths); the message names the file.
        """

        def bad(why: str) -> ResultFileError:
            return ResultFileError(f"{path} is not a readable varigain result: {why}")

        try:
            fh = open(path, "rb")  # closed by the with below
        except OSError as exc:
            raise bad(exc.strerror or str(exc)) from None
        with fh:
            try:
                _check_members(fh, bad)
                fh.seek(0)
                with np.load(fh, allow_pickle=False) as data:
                    missing = [k for k in ("meta", *ARRAYS) if k not in data.files]
                    if missing:
                        raise bad(f"it lacks {', '.join(missing[:4])}"
                                  + (" and more" if len(missing) > 4 else ""))  # fmt: skip
                    meta = json.loads(str(data["meta"]))
                    arrays = {name: data[name] for name in ARRAYS}
            except ResultFileError:
                raise
            except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError):
                empty = os.fstat(fh.fileno()).st_size == 0
                why = "it is empty" if empty else (
                    "it is not an intact npz archive")  # fmt: skip
                raise bad(why) from None
        if not isinstance(meta, dict) or not {"controller", "wall_time", "complete",
                                              "message"} <= set(meta):  # fmt: skip
            raise bad("its metadata are not a varigain Result's")
        rows = {name: arr.shape[0] if arr.ndim else -1 for name, arr in arrays.items()}
        if len(set(rows.values())) != 1:
            raise bad(f"its arrays have different numbers of rows ({rows})")
        return cls(
            **arrays,
            controller=str(meta["controller"]),
            wall_time=float(meta["wall_time"]),
            complete=bool(meta["complete"]),
            message=str(meta["message"]),
        )

    def to_csv(self, path: str | Path | BinaryIO) -> None:
        """One row per sample, one column per component, units in the header.

        Args:
            path: the CSV file, or a binary file object open for writing.
        """
        columns, header = [], []
        for name, (unit, _) in ARRAYS.items():
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.ndim == 1:
                columns.append(arr)
                header.append(f"{name} [{unit}]")
            else:
                for j in range(arr.shape[1]):
                    columns.append(arr[:, j])
                    header.append(f"{name}_{j + 1} [{unit}]")
        np.savetxt(path, np.column_stack(columns), delimiter=",", header=",".join(header),
                   comments="", fmt="%.10g")  # fmt: skip

    def equal(self, other: Result) -> bool:
        """Same arrays, bit for bit (the wall time may differ).

        Args:
            other: the Result to compare with.
        """
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name))
            for f in fields(self)
            if f.name in ARRAYS
        )


#: How much larger than the file its members may be once decompressed: :meth:`Result.save`
#: stores them uncompressed, so a legitimate file is about its own size; a 3 MB archive that
#: expands to gigabytes is refused before anything is decompressed.
MAX_EXPANSION = 16


def _check_members(fh: BinaryIO, bad: Any) -> None:
    """Refuse an archive that is no Result's before anything is decompressed.

    Its members may not expand far beyond the file (:data:`MAX_EXPANSION`), and its arrays'
    headers (read without their data) must be numbers of at most three dimensions with one
    row count.
    """
    size = os.fstat(fh.fileno()).st_size
    with zipfile.ZipFile(fh) as archive:
        infos = archive.infolist()
        total = sum(i.file_size for i in infos)
        if total > MAX_EXPANSION * size + (1 << 20):
            raise bad(f"its members would expand to {total / 1e6:.0f} MB from "
                      f"{size / 1e6:.2g} MB on disk")  # fmt: skip
        rows = {}
        for info in infos:
            name = info.filename.removesuffix(".npy")
            if name not in ARRAYS:
                continue
            with archive.open(info) as member:
                fmt = np.lib.format
                reader = (fmt.read_array_header_1_0 if fmt.read_magic(member) == (1, 0)
                          else fmt.read_array_header_2_0)  # fmt: skip
                shape, _, dtype = reader(member)
            if dtype.kind not in "fbiu" or dtype.hasobject or len(shape) > 3:
                raise bad(f"its array {name} is {dtype} of shape {shape}, not a Result's")
            rows[name] = shape[0] if shape else -1
        if len(set(rows.values())) > 1:
            raise bad(f"its arrays have different numbers of rows ({rows})")
