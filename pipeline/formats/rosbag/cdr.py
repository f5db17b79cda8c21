"""The CDR cursor: direct reads of the fields this reader knows the layout of."""

from __future__ import annotations

import math
import struct
from typing import Any, Literal

import numpy as np

I2 = struct.Struct("<iI")
D7 = struct.Struct("<7d")
D1 = struct.Struct("<d")


class Cdr:
    """A read cursor over one CDR message (4-byte encapsulation header, then aligned fields)."""

    __slots__ = ("buf", "e", "pos")

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
            raise ValueError("not a CDR message (bad encapsulation header)")
        self.buf = buf
        self.e: Literal["<", ">"] = "<" if buf[1] == 1 else ">"
        self.pos = 4

    def align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def u32(self) -> int:
        self.align(4)
        (v,) = struct.unpack_from(self.e + "I", self.buf, self.pos)
        self.pos += 4
        return int(v)

    def i32s(self, k: int) -> tuple[int, ...]:
        self.align(4)
        v = struct.unpack_from(f"{self.e}{k}i", self.buf, self.pos)
        self.pos += 4 * k
        return v

    def string(self) -> str:
        n = self.u32()
        if n < 1 or self.pos + n > len(self.buf):
            raise ValueError("string runs past the end of the message")
        s = self.buf[self.pos : self.pos + n - 1].decode()
        self.pos += n
        return s

    def f8s(self, k: int) -> tuple[float, ...]:
        self.align(8)
        v = struct.unpack_from(f"{self.e}{k}d", self.buf, self.pos)
        self.pos += 8 * k
        return v

    def header(self) -> tuple[int, str]:
        sec, nsec = self.i32s(2)
        return sec * 1_000_000_000 + (nsec & 0xFFFFFFFF), self.string()


def yaw_of(qx: Any, qy: Any, qz: Any, qw: Any) -> Any:
    """Yaw (rad) of quaternions (floats or arrays)."""
    if isinstance(qw, float):
        return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def checked_yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw (rad) of one quaternion; NaN where it is zero or not finite (no orientation)."""
    n = qx * qx + qy * qy + qz * qz + qw * qw
    if not 1e-12 < n < math.inf:
        return math.nan
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def checked_yaws(q: np.ndarray) -> np.ndarray:
    """Yaw (rad) of quaternions (n, 4) as x, y, z, w; NaN where one is zero or not finite."""
    n = (q * q).sum(axis=1)
    yaw = yaw_of(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    return np.where((n > 1e-12) & np.isfinite(n), yaw, np.nan)


def particle_array(data: bytes) -> tuple[int, str, np.ndarray]:
    """A ParticleCloud message as (stamp ns, frame id, (n, 8) float64 array of x, y, z, qx, qy,
    qz, qw, weight): one NumPy view of the CDR payload, no per-particle work."""
    c = Cdr(data)
    stamp, frame = c.header()
    n = c.u32()
    dt = np.dtype(np.float64).newbyteorder(c.e)
    if n == 0:
        return stamp, frame, np.zeros((0, 8), dtype=dt)
    c.align(8)
    if c.pos + 64 * n > len(data):
        raise ValueError(f"particle array of {n} runs past the end of the message")
    arr = np.frombuffer(data, dtype=dt, count=8 * n, offset=c.pos).reshape(n, 8)
    return stamp, frame, arr
