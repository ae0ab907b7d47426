"""Ingest speed of the robotics readers: MB/s and samples/s, reading every chunk of a log.

    python3 bench/ingest_robotics.py [--samples N] [--repeat R]

Writes one log per format of N IMU samples (accel + gyro at 200 Hz) and a magnetometer at
50 Hz on its own clock, with each ecosystem's own library (rosbags; pyulog on the committed
PX4 sample's definitions; pymavlink's DFMessage packer), plus the canonical CSV for scale,
then times ``read(path)`` and iterating its chunks (best of R). Needs fieldcal[ros,px4,ardupilot].
"""

from __future__ import annotations

import argparse
import struct
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fieldcal.io import csv, dataflash, ros, ulog
from fieldcal.recording import Recording

SAMPLE = Path(__file__).parent.parent / "tests" / "data" / "px4_ulog" / "sample_log_small.ulg"


def fake(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """IMU stamps (s), accel+gyro (n, 6), mag stamps (s) and field (m, 3, gauss)."""
    rng = np.random.default_rng(0)
    t = 10.0 + np.arange(n) / 200.0
    six = np.hstack([[0, 0, 9.8] + 0.01 * rng.normal(size=(n, 3)), 0.001 * rng.normal(size=(n, 3))])
    t_mag = np.arange(t[0] - 0.01, t[-1] + 0.03, 0.02)
    return t, six, t_mag, 0.2 + 0.01 * rng.normal(size=(len(t_mag), 3))


def write_ros(kind: str, path: Path, n: int) -> Path:
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    t, six, t_mag, mag = fake(n)
    store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.LATEST)
    ty = store.types
    head = {"seq": 0} if kind == "ros1" else {}

    def header(s: float) -> object:
        sec = int(s)
        return ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=int(round((s - sec) * 1e9))), frame_id="imu", **head)

    def vec(v: np.ndarray) -> object:
        return ty["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    events = [(s, "/imu", ty[ros.IMU](
        header=header(s), orientation=ty["geometry_msgs/msg/Quaternion"](x=0., y=0., z=0., w=1.),
        orientation_covariance=np.zeros(9), angular_velocity=vec(row[3:]),
        angular_velocity_covariance=np.zeros(9), linear_acceleration=vec(row[:3]),
        linear_acceleration_covariance=np.zeros(9))) for s, row in zip(t, six, strict=True)]
    events += [(s, "/mag", ty[ros.MAGNETIC_FIELD](header=header(s), magnetic_field=vec(v * 1e-4),
                                                  magnetic_field_covariance=np.zeros(9)))
               for s, v in zip(t_mag, mag, strict=True)]
    events.sort(key=lambda e: e[0])
    if kind == "ros1":
        path = path.with_suffix(".bag")
        writer: Writer1 | Writer2 = Writer1(path)
        serialize = store.serialize_ros1
    else:
        writer = Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3
                         if kind == "sqlite3" else StoragePlugin.MCAP)
        serialize = store.serialize_cdr
    with writer:
        conns = {"/imu": writer.add_connection("/imu", ros.IMU, typestore=store),
                 "/mag": writer.add_connection("/mag", ros.MAGNETIC_FIELD, typestore=store)}
        for s, topic, msg in events:
            writer.write(conns[topic], int(s * 1e9),
                         serialize(msg, ros.IMU if topic == "/imu" else ros.MAGNETIC_FIELD))
    return path


def write_ulog(path: Path, n: int) -> Path:
    import pyulog

    t, six, t_mag, mag = fake(n)
    log = pyulog.ULog(str(SAMPLE), ["sensor_accel", "sensor_gyro", "sensor_mag"])
    log._data_list = [d for d in log.data_list if d.multi_id == 0]  # one instance each
    for data in log.data_list:
        stamps, xyz = {"sensor_accel": (t, six[:, :3]), "sensor_gyro": (t, six[:, 3:]),
                       "sensor_mag": (t_mag, mag)}[data.name]
        for name, values in list(data.data.items()):
            data.data[name] = np.zeros(len(stamps), dtype=values.dtype)
        data.data["timestamp"] = np.round(stamps * 1e6).astype(np.uint64)
        for k, axis in enumerate("xyz"):
            data.data[axis] = xyz[:, k].astype(np.float32)
    log.write_ulog(str(path))
    return path


def write_dataflash(path: Path, n: int) -> Path:
    from pymavlink.DFReader import DFFormat, DFMessage

    t, six, t_mag, mag = fake(n)
    fmt = DFFormat(0x80, "FMT", 89, "BBnNZ", "Type,Length,Name,Format,Columns")
    specs = {"IMU": (1, "QBffffffIIfBBHH",
                     "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"),
             "MAG": (2, "QBhhhhhhhhhBI",
                     "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S")}
    defs = {name: DFFormat(k, name, 3 + struct.calcsize(DFFormat(k, name, 0, f, c).msg_struct),
                           f, c) for name, (k, f, c) in specs.items()}

    def pack(f: DFFormat, **values: object) -> bytes:
        return DFMessage(f, [values.get(c, 0) for c in f.columns], False, None).get_msgbuf()

    out = [pack(fmt, Type=d.type, Length=d.len, Name=name, Format=d.format,
                Columns=",".join(d.columns)) for name, d in defs.items()]
    events = [(s, pack(defs["IMU"], TimeUS=int(round(s * 1e6)), AccX=r[0], AccY=r[1], AccZ=r[2],
                       GyrX=r[3], GyrY=r[4], GyrZ=r[5])) for s, r in zip(t, six, strict=True)]
    events += [(s, pack(defs["MAG"], TimeUS=int(round(s * 1e6)), MagX=int(v[0] * 1e3),
                        MagY=int(v[1] * 1e3), MagZ=int(v[2] * 1e3)))
               for s, v in zip(t_mag, mag, strict=True)]
    events.sort(key=lambda e: e[0])
    path.write_bytes(b"".join(out + [buffer for _, buffer in events]))
    return path


def write_csv(path: Path, n: int) -> Path:
    t, six, _, _ = fake(n)
    np.savetxt(path, np.column_stack([t, six]), delimiter=",", fmt="%.9g",
               header="t,ax,ay,az,gx,gy,gz", comments="")
    return path


def size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.iterdir()) if path.is_dir() else path.stat().st_size


def timed(read: Callable[[], Recording], repeat: int) -> tuple[float, int]:
    best, rows = np.inf, 0
    for _ in range(repeat):
        start = time.perf_counter()
        rows = sum(len(chunk.t) for chunk in read().chunks())
        best = min(best, time.perf_counter() - start)
    return best, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=60_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    n = args.samples
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        logs = {
            "ROS 1 bag": (write_ros("ros1", folder / "a", n), ros.read),
            "ROS 2 bag, sqlite3": (write_ros("sqlite3", folder / "b", n), ros.read),
            "ROS 2 bag, mcap": (write_ros("mcap", folder / "c", n), ros.read),
            "PX4 ULog": (write_ulog(folder / "d.ulg", n), ulog.read),
            "ArduPilot DataFlash": (write_dataflash(folder / "e.bin", n), dataflash.read),
            "CSV (accel+gyro, for scale)": (write_csv(folder / "f.csv", n), csv.read),
        }
        print(f"{n} IMU samples (200 Hz) + magnetometer at 50 Hz; best of {args.repeat}\n")
        print("| format | file MB | rows out | s | MB/s | k rows/s |")
        print("|---|---:|---:|---:|---:|---:|")
        for name, (path, reader) in logs.items():
            seconds, rows = timed(lambda p=path, r=reader: r(p), args.repeat)  # type: ignore[misc]
            mb = size(path) / 1e6
            print(f"| {name} | {mb:.2f} | {rows} | {seconds:.3f} | {mb / seconds:.1f} | "
                  f"{rows / seconds / 1e3:.0f} |")


if __name__ == "__main__":
    main()
