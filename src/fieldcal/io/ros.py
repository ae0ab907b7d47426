"""ROS bags, read with rosbags (``pip install 'fieldcal[ros]'``).

Reads ROS 1 bags (``.bag``), ROS 2 bags (a folder with ``metadata.yaml`` and its sqlite3
``.db3`` or ``.mcap`` storage) and standalone MCAP files of ROS 2 messages:

==================================== ============ ==========================================
message                              triads       unit
==================================== ============ ==========================================
``sensor_msgs/msg/Imu``              accel, gyro  m/s^2 (linear_acceleration), rad/s
                                                  (angular_velocity)
``sensor_msgs/msg/MagneticField``    mag          µT (``uT``): ROS gives tesla, converted
                                                  here (× 1e6) to the unit magnetometers
                                                  are usually calibrated in
==================================== ============ ==========================================

``topic`` names the topics to read, comma-separated: at most one Imu topic, one
MagneticField topic and one ``sensor_msgs/msg/Temperature`` topic (``"/imu/data,/imu/mag,
/imu/temperature"``). By default the bag's Imu topic and its MagneticField topic are read,
each when there is exactly one; a bag with two topics of a type needs ``topic`` (the error
lists them). ROS has no sensor instances: ``instance`` is refused.

The sensor's temperature (°C) comes from a Temperature topic, read with the Imu topic: by
default the bag's one Temperature topic (with several, none, and a ``read`` note), or the one
``topic`` names. It is joined onto the Imu stamps as the field is (so Imu samples outside its
span are dropped); a NaN in it leaves it unread, with a note.

Time is each message's header stamp (``sec + nanosec·1e-9``, seconds in the clock of the
driver, usually Unix time), not the time the bag recorded it. An Imu topic and a MagneticField
topic are on their own stamps, so they are joined onto the Imu's time base: the field is
interpolated linearly at the Imu stamps, and Imu samples before the first or after the last
field sample are dropped (see ``fieldcal.io._streams``). Messages are decoded a chunk at a
time as rosbags iterates them (in bulk with numpy; rosbags' deserialiser for what that cannot
decode), so a long bag costs memory in proportion to a chunk. A bag that rosbags cannot open
or iterate to its end (truncated, unindexed, corrupt) is a FormatError.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Callable, Iterator
from itertools import compress, islice
from operator import itemgetter
from pathlib import Path
from typing import Any

import numpy as np

from fieldcal.errors import FormatError, InputError, detail
from fieldcal.io._streams import Merger, choices, library
from fieldcal.recording import Chunk, Recording

IMU = "sensor_msgs/msg/Imu"
MAGNETIC_FIELD = "sensor_msgs/msg/MagneticField"
TEMPERATURE = "sensor_msgs/msg/Temperature"
#: µT per tesla.
UT_PER_TESLA = 1e6

_MCAP_MAGIC = b"\x89MCAP"
_ROS1_MAGIC = b"#ROSBAG V2.0"
_SQLITE_MAGIC = b"SQLite format 3\x00"


def _rosbags() -> Any:
    return library("rosbags", "rosbags", "ros", "ROS bags and MCAP files")


def _open(path: Path) -> tuple[Any, bool]:
    """(reader, ros1) for ``path``; the reader is not opened yet."""
    _rosbags()
    from rosbags.rosbag1 import Reader as Reader1  # noqa: PLC0415 - optional library
    from rosbags.rosbag2 import Reader as Reader2  # noqa: PLC0415

    if not path.exists():
        raise InputError(f"{path} does not exist.")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise FormatError(f"{path} is a folder without metadata.yaml, not a ROS 2 bag: "
                              "give the bag's folder, or its .mcap file.")
        return Reader2(path), False
    with path.open("rb") as stream:
        magic = stream.read(16)
    if magic.startswith(_ROS1_MAGIC):
        return Reader1(path), True
    if magic.startswith(_MCAP_MAGIC):
        return Reader2(path), False
    if magic.startswith(_SQLITE_MAGIC):
        raise FormatError(f"{path} is the storage file of a ROS 2 bag: give the bag's folder "
                          "(the one with metadata.yaml) instead.")
    raise FormatError(f"{path} is neither a ROS 1 bag, a ROS 2 bag folder nor an MCAP file.")


def _deserializer(ros1: bool) -> Callable[[bytes, str], Any]:
    """Deserialise one message with rosbags, its type store made on first use.

    Making the store imports and builds every ROS 2 distribution's types (0.9 s of a bag's
    read), which only a message numpy cannot decode needs.
    """
    made: list[Any] = []

    def deserialize(raw: bytes, msgtype: str) -> Any:
        if not made:
            from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

            store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
            made.append(store.deserialize_ros1 if ros1 else store.deserialize_cdr)
        return made[0](raw, msgtype)
    return deserialize


def _broken(path: Path, err: Exception) -> FormatError:
    repair = ("reindex it (rosbag reindex)" if path.suffix == ".bag" else
              "recover it (mcap recover)" if path.suffix == ".mcap" else
              "reindex it (ros2 bag reindex)")
    return FormatError(f"{path} is truncated or corrupt ({detail(err)}): {repair} or record it "
                       "again.")


def _errors() -> tuple[type[Exception], ...]:
    """List what rosbags and its storage raise on a broken bag.

    OverflowError: a corrupt length sought or read past any file; MemoryError: a corrupt
    chunk size allocated; TypeError: a sqlite3 column holding text where rosbags adds numbers.
    """
    from rosbags.rosbag1 import ReaderError as Reader1Error  # noqa: PLC0415
    from rosbags.rosbag2 import ReaderError as Reader2Error  # noqa: PLC0415
    from rosbags.serde import SerdeError  # noqa: PLC0415

    storage: tuple[type[Exception], ...] = ()
    try:  # rosbags reads sqlite3 storage with apsw
        import apsw  # noqa: PLC0415

        storage = (apsw.Error,)
    except ImportError:
        pass
    return (Reader1Error, Reader2Error, SerdeError, sqlite3.Error, *storage, struct.error, EOFError,
            ValueError, KeyError, IndexError, AssertionError, OSError, OverflowError, MemoryError,
            TypeError)


def topics(path: Path) -> dict[str, str]:
    """Topics of the bag fieldcal reads (Imu, MagneticField, Temperature) -> their type."""
    reader, _, found = _opened(path)
    reader.close()
    return found


def _opened(path: Path) -> tuple[Any, bool, dict[str, str]]:
    """Open the bag: (its reader, open; ros1; the topics fieldcal reads -> their type).

    Opening a sqlite3 bag counts its messages, reading the whole file (4 s of 395 MB).
    """
    try:
        reader, ros1 = _open(path)
        reader.open()
        try:
            return reader, ros1, {c.topic: c.msgtype for c in reader.connections
                                  if c.msgtype in (IMU, MAGNETIC_FIELD, TEMPERATURE)}
        except BaseException:
            reader.close()
            raise
    except _errors() as err:
        raise _broken(path, err) from err


def _choose(path: Path, found: dict[str, str], topic: str | None,
            notes: list[str]) -> dict[str, str]:
    """Message type -> topic, as :func:`read` documents."""
    of_type = {kind: [name for name, msgtype in found.items() if msgtype == kind]
               for kind in (IMU, MAGNETIC_FIELD, TEMPERATURE)}
    if topic is None:
        # Bags read before temperatures were read stay readable: several Temperature
        # topics (a CPU's, a battery's) are none of them read, and said so.
        several = of_type.pop(TEMPERATURE)
        if len(several) == 1 and of_type[IMU]:
            of_type[TEMPERATURE] = several
        elif len(several) > 1 and of_type[IMU]:
            notes.append(f"temperature not read: {len(several)} Temperature topics "
                         f"({choices(several)}); name the IMU's in --topic to read it")
        for kind, names in of_type.items():
            if len(names) > 1:
                raise InputError(f"{path} has {len(names)} {kind.rsplit('/', 1)[1]} topics "
                                 f"({choices(names)}): pass --topic to choose one (the IMU "
                                 "and magnetometer topics comma-separated).")
        chosen = {kind: names[0] for kind, names in of_type.items() if names}
        if not chosen:
            raise FormatError(f"{path} has no sensor_msgs/Imu or MagneticField topic; its "
                              f"topics are not sensor data fieldcal reads.")
        return chosen
    chosen = {}
    for name in (part.strip() for part in topic.split(",")):
        if name not in found:
            raise InputError(f"{path} has no Imu, MagneticField or Temperature topic {name!r}; "
                             f"those it has: {choices(found)}.")
        if found[name] in chosen:
            raise InputError(f"--topic names two {found[name].rsplit('/', 1)[1]} topics "
                             f"({chosen[found[name]]!r}, {name!r}): give at most one of each.")
        chosen[found[name]] = name
    if TEMPERATURE in chosen and IMU not in chosen:
        raise InputError(f"--topic names the Temperature topic {chosen[TEMPERATURE]!r} without "
                         "an Imu topic: the temperature is read with the IMU it belongs to.")
    return chosen


def read(path: Path, *, topic: str | None = None, instance: int | None = None) -> Recording:
    """Read a ROS bag or MCAP file.

    Parameters
    ----------
    path : Path
        A ROS 1 ``.bag``, a ROS 2 bag folder, or an ``.mcap`` file.
    topic : str, optional
        Comma-separated topics: at most one ``sensor_msgs/msg/Imu`` and one
        ``sensor_msgs/msg/MagneticField`` topic. Default: the one of each type the bag has.
    instance : None
        ROS has no instances; refused.

    Returns
    -------
    Recording
        Time in seconds (the messages' header stamps); accel in m/s², gyro in rad/s, mag in
        µT, each shape (N, 3) in the frame the messages name (``frame_id``). The field is
        joined onto the Imu topic's time base. Read again from the bag on every pass.

    Raises
    ------
    InputError
        rosbags is not installed, ``instance`` is given, or the topics are not there.
    FormatError
        The bag is broken.
    """
    if instance is not None:
        raise InputError("A ROS bag has no sensor instances: choose the sensor with --topic.")
    reader, ros1, found = _opened(path)
    notes: list[str] = []
    try:
        chosen = _choose(path, found, topic, notes)
        temperature = (_temperatures(path, reader, chosen, ros1, notes)
                       if TEMPERATURE in chosen else None)
    except BaseException:
        reader.close()
        raise
    # The first pass reads with the reader opened here: a second open counted the messages
    # again, as long as rosbags' whole iteration of a sqlite3 bag.
    held = [reader]
    labels: dict[str, str] = {}
    if IMU in chosen:
        labels.update(accel=chosen[IMU], gyro=chosen[IMU])
    if MAGNETIC_FIELD in chosen:
        labels["mag"] = chosen[MAGNETIC_FIELD]
    units = {"accel": "m/s^2", "gyro": "rad/s", "mag": "uT"}

    def chunks(rows: int) -> Iterator[Chunk]:
        # accel and gyro share the Imu's stamps: one stream of six columns, under accel.
        merger = Merger(str(path), {name: f"topic {label}"
                                    for name, label in labels.items() if name != "gyro"}
                        | ({} if temperature is None
                           else {"temperature": f"topic {chosen[TEMPERATURE]}"}))
        if temperature is not None:
            merger.push("temperature", *temperature)
        try:
            reader = held.pop() if held else _opened(path)[0]
            deserialize = _deserializer(ros1)
            try:
                wanted = [c for c in reader.connections if c.topic in chosen.values()
                          and c.msgtype in chosen and c.msgtype != TEMPERATURE]
                yield from _in_order(reader, wanted, merger, rows, labels,
                                     lambda raws, kind: _decode(raws, kind, ros1, deserialize))
            finally:
                reader.close()
        except _errors() as err:
            raise _broken(path, err) from err
        yield from _split(merger.pop(rows, final=True), labels)
        merger.check_done()

    return Recording(source=str(path), triads=tuple(labels),
                     units={name: units[name] for name in labels}, time="column",
                     clock_known=True, _read=chunks, notes=tuple(notes),
                     temperature=None if temperature is None else "stated")


def _temperatures(path: Path, reader: Any, chosen: dict[str, str], ros1: bool,
                  notes: list[str]) -> tuple[np.ndarray, np.ndarray] | None:
    """Return the Temperature topic's stamps (n,) s and values (n, 1) °C, or None (noted).

    Read whole before the triads, so that a topic that cannot be joined leaves it unread
    rather than refusing a bag that read before temperatures did: a NaN (a sensor that does
    not know its temperature), or stamps that end before the Imu's first (a driver that
    leaves the header's stamp 0). A Temperature topic is slow (1 to 100 Hz), a message 16
    bytes here, and rosbags reads only its messages (and the Imu topic's first).
    """
    topic = chosen[TEMPERATURE]
    deserialize = _deserializer(ros1)

    def decoded(name: str, msgtype: str, count: int | None) -> np.ndarray:
        wanted = [c for c in reader.connections if c.topic == name and c.msgtype == msgtype]
        try:
            raws = [raw for _, _, raw in islice(reader.messages(connections=wanted), count)]
            return _decode(raws, msgtype, ros1, deserialize)
        except _errors() as err:
            raise _broken(path, err) from err

    data = decoded(topic, TEMPERATURE, None)
    first_imu = decoded(chosen[IMU], IMU, 1)[:, 0]
    unknown = int(np.count_nonzero(~np.isfinite(data[:, 1])))
    why = (f"is NaN or infinite in {unknown} of {len(data)} messages" if unknown
           else "holds no messages" if not len(data)
           else f"ends (t = {data[-1, 0]:.3f} s) before topic {chosen[IMU]} starts "
                f"(t = {first_imu[0]:.3f} s): its stamps are on another clock"
           if len(first_imu) and data[-1, 0] < first_imu[0] else None)
    if why:
        notes.append(f"temperature not read: topic {topic} {why}")
        return None
    return data[:, 0], data[:, 1:]


def _in_order(reader: Any, wanted: list[Any], merger: Merger, rows: int,
              labels: dict[str, str], decode: Callable[[list[bytes], str], np.ndarray]
              ) -> Iterator[Chunk]:
    """Read the topics' messages in the bag's order, ``rows`` at a time, decoded per topic.

    A batch is split by topic with numpy on the identity of each message's connection
    (rosbags hands out its own connection objects), so no Python statement runs per
    message: a loop that looked at each message's type cost as much as rosbags' iteration.
    """
    messages = reader.messages(connections=wanted)
    kinds = [(kind, np.array([id(c) for c in wanted if c.msgtype == kind]))
             for kind in (IMU, MAGNETIC_FIELD)]
    while True:
        decoded: dict[str, list[np.ndarray]] = {kind: [] for kind, _ in kinds}
        taken = 0
        # Taken from rosbags _BATCH messages at a time and decoded at once: a whole chunk's
        # messages held as Python objects (16 MB at 50,000) made rosbags' own iteration
        # twice as slow, each new message object landing in memory no cache still held.
        while taken < rows and (batch := list(islice(messages, min(_BATCH, rows - taken)))):
            taken += len(batch)
            owner = np.fromiter(map(id, map(_CONNECTION, batch)), np.int64, len(batch))
            for kind, ids in kinds:
                mine = np.isin(owner, ids)
                if mine.all():
                    decoded[kind].append(decode(list(map(_RAW, batch)), kind))
                elif mine.any():
                    decoded[kind].append(decode(list(map(_RAW, compress(batch, mine.tolist()))),
                                                kind))
        if not taken:
            return
        for kind, parts in decoded.items():
            if parts:
                _push(merger, kind, np.concatenate(parts))
        yield from _split(merger.pop(rows), labels)


#: Messages taken from rosbags at a time (:func:`_in_order`).
_BATCH = 4096
_CONNECTION = itemgetter(0)  # (connection, timestamp, raw message) -> its connection
_RAW = itemgetter(2)  # (connection, timestamp, raw message) -> the raw message

#: Message -> the float64 fields after its header (the message's fixed tail), and where the
#: triads' axes are among them: Imu's linear_acceleration then angular_velocity (after the
#: orientation and its covariance), MagneticField's magnetic_field.
_TAIL = {IMU: (37, [25, 26, 27, 13, 14, 15]), MAGNETIC_FIELD: (12, [0, 1, 2]),
         TEMPERATURE: (2, [0])}


def _decode(raws: list[bytes], msgtype: str, ros1: bool,
            deserialize: Any) -> np.ndarray:
    """Stamps (s) and triad columns, shape (n, 1 + 6 or 3), of serialised messages.

    Messages of one length are decoded together with numpy: after the header (stamp,
    frame_id) both ROS 1 and little-endian CDR hold the float64 fields packed, ending the
    message (CDR aligns them to 8 bytes, which a fixed length keeps in place). A group that
    does not check out (big-endian CDR, an odd length) goes through rosbags' deserialiser.
    """
    tail, picked = _TAIL[msgtype]
    out = np.empty((len(raws), 1 + len(picked)))
    lengths = np.fromiter(map(len, raws), np.int64, len(raws))
    for length in np.unique(lengths).tolist():
        rows = np.flatnonzero(lengths == length)
        start = length - 8 * tail
        joined = b"".join(raws) if len(rows) == len(raws) else b"".join([raws[i] for i in rows])
        if start >= 16:
            # A view of the messages as records: only the fields read are touched (a copy of
            # each message's tail, to align it, was a third of the decoding).
            fields = np.frombuffer(joined, np.dtype({
                "names": ["head", "sec", "nanosec", "text", "floats"],
                "formats": ["<u2", "<u4" if ros1 else "<i4", "<u4", "<u4", ("<f8", tail)],
                "offsets": [0, 4, 8, 12, start], "itemsize": length}))
            text = fields["text"].astype(np.int64)
            if ros1:  # seq, sec, nsec, frame_id: no padding
                fits = np.all(16 + text == start)
            else:  # encapsulation (00 01: little-endian CDR), sec, nanosec, frame_id, padding
                fits = (np.all(fields["head"] == 0x0100)
                        and np.all(4 + -(-(12 + text) // 8) * 8 == start))
            if fits:
                out[rows, 0] = fields["sec"] + fields["nanosec"] * 1e-9
                out[rows, 1:] = fields["floats"][:, picked]
                continue
        for i in rows:
            out[i] = _fields(deserialize(raws[i], msgtype), msgtype)
    return out


def _fields(msg: Any, msgtype: str) -> list[float]:
    """Stamp (s) and triad columns of one deserialised message."""
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    if msgtype == IMU:
        a, w = msg.linear_acceleration, msg.angular_velocity
        return [stamp, a.x, a.y, a.z, w.x, w.y, w.z]
    if msgtype == TEMPERATURE:
        return [stamp, msg.temperature]
    m = msg.magnetic_field
    return [stamp, m.x, m.y, m.z]


def _push(merger: Merger, msgtype: str, data: np.ndarray) -> None:
    """Hand decoded messages to the merger (accel carries the gyro as columns 3-5)."""
    if msgtype == IMU:
        merger.push("accel", data[:, 0], data[:, 1:])
    else:
        merger.push("mag", data[:, 0], data[:, 1:] * UT_PER_TESLA)


def _split(chunks: Iterator[Chunk], labels: dict[str, str]) -> Iterator[Chunk]:
    """Chunks with the Imu's six columns split into accel and gyro, the temperature apart."""
    for chunk in chunks:
        triads = dict(chunk.triads)
        if "accel" in triads:
            six = triads.pop("accel")
            triads = {"accel": six[:, :3], "gyro": six[:, 3:], **triads}
        temperature = triads.get("temperature")
        yield Chunk(t=chunk.t, triads={name: triads[name] for name in labels},
                    temperature=None if temperature is None else temperature[:, 0])
