"""Column stores and scientific files: Parquet and Feather (pyarrow), HDF5 (h5py), MATLAB.

Naming convention, the same in every format (names are matched case-insensitively):

* **Columns** (Parquet, Feather; 1-D datasets or vectors in HDF5 and MATLAB files): named as
  the canonical CSV's, ``t``, ``ax ay az``, ``gx gy gz``, ``mx my mz``, in any spelling
  :mod:`fieldcal.io.columns` knows (``AccX``, ``gyro_x``, ``Time (s)``), or mapped onto those
  names with the ``columns`` option exactly as for a CSV (``{"ax": "acc1_x", "t": "time"}``).
  A time column named in ms, µs or ns is refused (a CSV's is converted).
* **Triad matrices** (HDF5 and MATLAB files): a 2-D dataset or variable whose name starts with
  ``acc`` (accel), ``gyr`` (gyro), ``mag`` or ``compass`` (mag), such as ``accel``,
  ``gyroscope`` or ``accelBuffer``. Its short axis holds ``x, y, z`` (3 wide) or ``t, x, y, z``
  (4 wide, the triad's own time stamps); N x 3 and 3 x N are both read, so a MATLAB matrix
  reads the same whether v5 (stored as written) or v7.3 (HDF5, stored transposed).
  Triads without their own time column share the group's ``t`` (or none); all must then
  have the same length.
* **Groups** (HDF5): the root group, or the one named by ``topic`` (``"/imu"``).
* **Several files** (a recording folder such as ``set-2/full-sphere/``, or a list of files):
  each file contributes the triads it holds; files without any (a temperature log) are
  skipped, a triad found twice is refused.

Time bases: triads on one time base (one table, or equal time stamps) are paired row by
row. A triad on its own time base (a magnetometer sampled apart from the accelerometer) is
**linearly interpolated** onto the first triad's time stamps (accel's, else gyro's), and the
recording is cut to the span every triad covers, so nothing is extrapolated; read such a
triad alone (``sensors``) to keep its own samples untouched.

Streaming: Parquet is read a row group batch at a time (``iter_batches``), Feather a record
batch at a time, HDF5 a slice at a time, so memory stays flat with the
file's size. A MATLAB v5 file has no chunked layout: scipy.io reads it whole.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from fieldcal.errors import FormatError, InputError, detail, option
from fieldcal.io.columns import (
    ColumnMap,
    map_columns,
    shown_names,
    triad_hint,
    triad_like,
    unit_notes,
)
from fieldcal.recording import (
    CHUNK_ROWS,
    MAX_ABS_VALUE,
    TRIADS,
    Chunk,
    Recording,
    check_rate,
)

#: Name prefix (lower case) of a triad matrix -> the triad it holds.
MATRIX_PREFIXES = (("acc", "accel"), ("gyr", "gyro"), ("mag", "mag"), ("compass", "mag"))

#: pip extra that installs each optional module.
EXTRAS = {"pyarrow": "parquet", "h5py": "hdf5", "scipy": "hdf5"}

#: A block of samples: time stamps (None when the table has none) and triad -> (n, 3).
Block = tuple[np.ndarray | None, dict[str, np.ndarray]]


def need(module: str, what: str) -> ModuleType:
    """Import an optional module, or an InputError naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        top = module.split(".")[0]
        raise InputError(f"Reading {what} needs {top}, which is not installed: "
                         f"pip install 'fieldcal[{EXTRAS[top]}]'.") from err


@dataclass(frozen=True, kw_only=True)
class Table:
    """Triads on one time base in one file: how to stream them.

    ``where`` maps each triad to where it is read (for messages and ``describe``);
    ``read(rows)`` yields blocks of at most ``rows`` samples.
    """

    path: Path
    where: dict[str, str]
    count: int
    timed: bool
    read: Callable[[int], Iterator[Block]]
    #: How the column names were read: the units they state (a time column's is applied).
    named: ColumnMap | None = None


# ---------------------------------------------------------------------------------------------
# Column layouts (Parquet, Feather, and 1-D datasets)

def _column_names(names: Sequence[str], columns: Mapping[str, str],
                  path: Path) -> ColumnMap:
    """Map the columns present onto the canonical names, as in a CSV.

    Returns how they map (``found``: canonical -> the file's name) and the units their
    names state, by the spellings of :mod:`fieldcal.io.columns`.
    """
    return map_columns(list(names), columns, source=str(path), label="columns")


def _column_triads(found: Mapping[str, str]) -> list[str]:
    return [name for name, cols in TRIADS.items() if all(c in found for c in cols)]


def _no_triad(path: Path, names: Sequence[str]) -> FormatError:
    hint = triad_hint(triad_like(names), "accel")
    return FormatError(f"{path} has no complete sensor triad (ax,ay,az / gx,gy,gz / mx,my,mz); "
                       f"its columns are: {shown_names(list(names)) or 'none'}. Rename them or "
                       f"map them with {option('columns')} ax=NAME,...{hint}")


def _once(path: Path, names: Sequence[str], columns: Mapping[str, str],
          found: Mapping[str, str]) -> None:
    """Refuse a column read under a name that more than one of the file's columns has.

    The same name, or case aside when matched case aside: Parquet reads one of them by
    position (calibrated ax was written into ay), Feather none.
    """
    for canonical in found:
        source = columns.get(canonical, canonical)
        same = ([n for n in names if n == source] if source in names
                else [n for n in names if n.lower() == source.lower()])
        if len(same) > 1:
            raise FormatError(f"{path} has {len(same)} columns named "
                              f"{', '.join(dict.fromkeys(same))}: which one is {canonical} is "
                              "ambiguous; rename the others.")


def _arrow_table(path: Path, schema: Any, count: int, columns: Mapping[str, str],
                 batches: Callable[[list[str], int], Iterator[Any]]) -> Table:
    pyarrow = need("pyarrow", f"{path}")
    names = schema.names
    named = _column_names(names, columns, path)
    found = named.found
    _once(path, names, columns, found)
    triads = _column_triads(found)
    if not triads:
        raise _no_triad(path, names)
    wanted = (["t"] if "t" in found else []) + [c for n in triads for c in TRIADS[n]]
    sources = [found[c] for c in wanted]
    for name in sources:
        kind = schema.field(name).type
        if not (pyarrow.types.is_integer(kind) or pyarrow.types.is_floating(kind)):
            raise FormatError(f"{path}: column {name} holds {kind} values, not numbers: write "
                              "it as integers or floats (time as seconds).")

    def read(rows: int) -> Iterator[Block]:
        for batch in batches(sources, rows):
            values = np.empty((batch.num_rows, len(wanted)))
            for index, name in enumerate(sources):
                column = batch.column(index)
                if column.null_count:
                    raise FormatError(f"{path}: column {name} has missing (null) values: "
                                      "remove or repair those rows.")
                values[:, index] = column.to_numpy(zero_copy_only=False)
            offset = 1 if "t" in found else 0
            yield (values[:, 0] / named.ticks_per_s if offset else None,  # t_ms: seconds
                   {n: values[:, offset + 3 * i:offset + 3 * i + 3]
                    for i, n in enumerate(triads)})

    where = {n: "columns " + ",".join(found[c] for c in TRIADS[n]) for n in triads}
    return Table(path=path, where=where, count=count, timed="t" in found, read=read,
                 named=named)


def _arrow_errors(path: Path, kind: str) -> tuple[type[BaseException], ...]:
    pyarrow = need("pyarrow", f"{path} ({kind})")
    return (pyarrow.ArrowException, OSError)


def parquet_table(path: Path, columns: Mapping[str, str]) -> Table:
    """Open a Parquet file as a Table, read a batch of ``rows`` at a time.

    Parameters
    ----------
    path : Path
        A Parquet file.
    columns : Mapping of str to str
        Canonical name -> the file's column name, for columns its names do not tell.

    Returns
    -------
    Table
        Its triads on its time column (or untimed), each (N, 3) in the raw units the column
        names state or the caller gives.
    """
    parquet = need("pyarrow.parquet", f"{path} (Parquet)")
    errors = _arrow_errors(path, "Parquet")
    try:
        file = parquet.ParquetFile(path, pre_buffer=False)
        schema, count = file.schema_arrow, file.metadata.num_rows
    except errors as err:
        raise FormatError(f"{path} is not a readable Parquet file ({detail(err)}): "
                          "is it truncated? Export it again.") from err

    def batches(sources: list[str], rows: int) -> Iterator[Any]:
        try:
            # pre_buffer=False: pre-buffering holds the row groups read ahead, so memory grew
            # with the file's size (bench/results/ingest.md); without it, it stays flat.
            with parquet.ParquetFile(path, pre_buffer=False) as opened:
                yield from opened.iter_batches(batch_size=rows, columns=sources)
        except errors as err:
            raise FormatError(f"{path}: Parquet data unreadable ({detail(err)}): is it "
                              "truncated? Export it again.") from err

    return _arrow_table(path, schema, count, columns, batches)


def feather_table(path: Path, columns: Mapping[str, str]) -> Table:
    """Open a Feather (Arrow IPC file) log as a Table, read a record batch at a time.

    Parameters
    ----------
    path : Path
        A Feather or Arrow IPC file.
    columns : Mapping of str to str
        Canonical name -> the file's column name, for columns its names do not tell.

    Returns
    -------
    Table
        As :func:`parquet_table`'s.
    """
    pyarrow = need("pyarrow", f"{path} (Feather)")
    ipc = need("pyarrow.ipc", f"{path} (Feather)")
    errors = _arrow_errors(path, "Feather")
    try:
        with pyarrow.OSFile(str(path)) as source:
            reader = ipc.open_file(source)
            schema = reader.schema
            count = sum(reader.get_batch(i).num_rows for i in range(reader.num_record_batches))
    except errors as err:
        raise FormatError(f"{path} is not a readable Feather file ({detail(err)}): is it "
                          "truncated? Export it again.") from err

    def batches(sources: list[str], rows: int) -> Iterator[Any]:
        try:
            # A file, not a memory map: the mapped pages read would stay resident, so memory
            # would grow with the file's size; read, a batch at a time, it stays flat.
            with pyarrow.OSFile(str(path)) as source:
                reader = ipc.open_file(source)
                for i in range(reader.num_record_batches):
                    batch = reader.get_batch(i).select(sources)
                    for start in range(0, batch.num_rows, max(1, rows)):
                        yield batch.slice(start, rows)
        except errors as err:
            raise FormatError(f"{path}: Feather data unreadable ({detail(err)}).") from err

    return _arrow_table(path, schema, count, columns, batches)


# ---------------------------------------------------------------------------------------------
# Named arrays (HDF5 datasets, MATLAB variables)

@dataclass(frozen=True)
class _Array:
    """A numeric array of a file, viewed as samples along ``axis``."""

    name: str
    shape: tuple[int, ...]
    get: Callable[[slice], np.ndarray]  #: samples start:stop -> (n,) or (n, width)
    #: A vector's samples start:stop written into a contiguous float64 (n,) (no copy made).
    into: Callable[[slice, np.ndarray], None] | None = None

    @property
    def samples(self) -> int:
        return max(self.shape) if self.shape else 0


def _sample_view(name: str, shape: tuple[int, ...],
                 take: Callable[[tuple[slice, ...]], np.ndarray],
                 fill: Callable[[tuple[slice | int, ...], np.ndarray], None] | None = None
                 ) -> _Array | None:
    """View an array as samples.

    A vector (n,) or a matrix whose short side is 3 or 4 wide (either orientation); None
    for other shapes. ``fill(index, out)``, when given, reads a vector's samples straight
    into ``out`` (the index holds 0 on its unit axes, so the selection is 1-D).
    """
    dims = [d for d in shape if d != 1]
    if len(dims) == 1:
        long = shape.index(dims[0])

        def vector(span: slice) -> np.ndarray:
            index = tuple(span if i == long else slice(None) for i in range(len(shape)))
            return np.asarray(take(index), dtype=float).reshape(-1)

        into = None
        if fill is not None:
            def into(span: slice, out: np.ndarray) -> None:
                fill(tuple(span if i == long else 0 for i in range(len(shape))), out)

        return _Array(name, (dims[0],), vector, into)
    if len(shape) != 2:
        return None
    rows, cols = shape
    if cols in (3, 4) and (rows > cols or rows not in (3, 4)):
        return _Array(name, (rows, cols),
                      lambda span: np.asarray(take((span, slice(None))), dtype=float))
    if rows in (3, 4):
        return _Array(name, (cols, rows),
                      lambda span: np.asarray(take((slice(None), span)), dtype=float).T)
    return None


def _array_tables(path: Path, arrays: Sequence[_Array], columns: Mapping[str, str],
                  where_prefix: str,
                  opened: Callable[[], AbstractContextManager[Any]] = nullcontext
                  ) -> list[Table]:
    """Tables of a group's arrays, by the module's naming convention.

    ``opened()`` holds the file open for one pass over it (its arrays read through it).
    """
    vectors = {a.name: a for a in arrays if len(a.shape) == 1}
    named = _column_names(list(vectors), columns, path)
    found = named.found
    _once(path, list(vectors), columns, found)
    shared: dict[str, Any] = {n: [vectors[found[c]] for c in TRIADS[n]]
                              for n in _column_triads(found)}
    own: dict[str, _Array] = {}
    for array in arrays:
        if len(array.shape) != 2:
            continue
        triad = next((t for prefix, t in MATRIX_PREFIXES if array.name.lower().startswith(prefix)),
                     None)
        if triad is None:
            continue
        if triad in shared or triad in own:
            raise FormatError(f"{path}: {triad} is held twice ({_held(shared, own, triad)} and "
                              f"{array.name}): keep one, or map columns with "
                              f"{option('columns')}.")
        if array.shape[1] == 4:
            own[triad] = array
        else:
            shared[triad] = array
    tables = []
    if shared:
        t = vectors[found["t"]] if "t" in found else None
        lengths = {n: (v[0].samples if isinstance(v, list) else v.samples)
                   for n, v in shared.items()}
        if t is not None:
            lengths["t"] = t.samples
        if len(set(lengths.values())) > 1:
            raise FormatError(f"{path}: the arrays sharing one time base differ in length "
                              f"({', '.join(f'{k} {v}' for k, v in lengths.items())}): "
                              "give each triad its time or cut them to one length.")

        read = _shared_reader(shared, t, named.ticks_per_s, next(iter(lengths.values())),
                              opened)
        where = {n: where_prefix + (",".join(c.name for c in v) if isinstance(v, list)
                                    else f"{v.name} ({v.samples}x3)")
                 for n, v in shared.items()}
        tables.append(Table(path=path, where=where, count=next(iter(lengths.values())),
                            timed=t is not None, read=read, named=named))
    for triad, array in own.items():
        def read_own(rows: int, array: _Array = array, triad: str = triad) -> Iterator[Block]:
            with opened():
                for start in range(0, array.samples, max(1, rows)):
                    values = array.get(slice(start, min(start + rows, array.samples)))
                    yield values[:, 0], {triad: values[:, 1:]}

        tables.append(Table(path=path, where={triad: f"{where_prefix}{array.name} "
                                              f"({array.samples}x4: t,x,y,z)"},
                            count=array.samples, timed=True, read=read_own))
    return tables


def _column(vector: _Array, span: slice, out: np.ndarray) -> np.ndarray:
    """Read the vector's samples ``span`` into ``out``, and return it."""
    if vector.into is None:
        out[:] = vector.get(span)
    else:
        vector.into(span, out)
    return out


def _shared_reader(shared: Mapping[str, Any], t: _Array | None, ticks_per_s: float, count: int,
                   opened: Callable[[], AbstractContextManager[Any]]
                   ) -> Callable[[int], Iterator[Block]]:
    """Read triads (three vectors, or a matrix) on one time base ``rows`` samples at a time."""
    def read(rows: int) -> Iterator[Block]:
        with opened():
            for start in range(0, count, max(1, rows)):
                span = slice(start, min(start + rows, count))
                # A vector read into one buffer, then into its triad's column: no copy per
                # column (a column_stack), and the triad row-major as every reader's.
                each = np.empty(span.stop - start)
                triads = {}
                for n, v in shared.items():
                    if not isinstance(v, list):
                        triads[n] = v.get(span)
                        continue
                    triads[n] = np.empty((len(each), 3))
                    for k, vector in enumerate(v):
                        triads[n][:, k] = _column(vector, span, each)
                stamps = None
                if t is not None:
                    stamps = _column(t, span, np.empty(len(each)))
                    if ticks_per_s != 1:  # t_ms: seconds
                        stamps = stamps / ticks_per_s
                yield stamps, triads
    return read


def _held(shared: Mapping[str, Any], own: Mapping[str, _Array], triad: str) -> str:
    if triad in own:
        return own[triad].name
    value = shared[triad]
    return ",".join(c.name for c in value) if isinstance(value, list) else value.name


#: Most an HDF5 dataset's chunk cache holds while a pass reads it (a chunk larger is read
#: from the file as each slice needs it).
H5_CACHE_BYTES = 64 << 20
#: What h5py raises on a corrupt file: OSError mostly, RuntimeError for a broken B-tree or
#: symbol table, KeyError, ValueError and TypeError for broken object headers.
_H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError)


def hdf5_tables(path: Path, columns: Mapping[str, str], topic: str | None = None,
                *, kind: str = "HDF5") -> list[Table]:
    """Open the datasets of an HDF5 file's group as Tables; MAT v7.3 files too.

    Parameters
    ----------
    path : Path
        An HDF5 or MATLAB v7.3 file.
    columns : Mapping of str to str
        Canonical name -> the dataset's name, for datasets their names do not tell.
    topic : str, optional
        The group to read; the root by default.
    kind : str, optional
        The format's name for messages (``"HDF5"``, ``"MATLAB v7.3"``).

    Returns
    -------
    list of Table
        The triads its datasets hold (vectors (N,) per axis, or matrices of 3 or 4
        columns, ``x, y, z`` or ``t, x, y, z``, in either orientation) in raw units, read
        from the file a slice at a time.
    """
    h5py = need("h5py", f"{path} ({kind})")
    group_name = topic or "/"
    try:
        with h5py.File(path, "r") as file:
            if group_name not in file or not isinstance(file[group_name], h5py.Group):
                groups = [name for name, item in file.items() if isinstance(item, h5py.Group)]
                raise InputError(f"{path} has no group {group_name!r}"
                                 + (f" (groups: {', '.join(groups[:12])})" if groups else "")
                                 + ".")
            # MATLAB stores text as uint16 arrays: numbers, but no samples.
            datasets = {name: item for name, item in file[group_name].items()
                        if isinstance(item, h5py.Dataset) and item.dtype.kind in "fiu"
                        and item.attrs.get("MATLAB_class") != b"char"}
            shapes = {name: item.shape for name, item in datasets.items()}
            # Room in each dataset's chunk cache for its chunk (HDF5's default is 1 MiB).
            cache_bytes = max([1 << 20] + [2 * item.dtype.itemsize * int(np.prod(item.chunks))
                                           for item in datasets.values() if item.chunks])
            cache_bytes = min(cache_bytes, H5_CACHE_BYTES)
            groups = [name for name, item in file[group_name].items()
                      if isinstance(item, h5py.Group)]
            if not shapes and groups:
                raise InputError(f"{path} has no numeric dataset in {group_name!r}, only the "
                                 f"groups {', '.join(groups[:12])}: read one with --topic "
                                 "(topic=...).")
    except _H5_ERRORS as err:
        raise FormatError(f"{path} is not a readable {kind} file ({detail(err)}): is it "
                          "truncated? Save it again.") from err

    held: dict[str, Any] = {"passes": 0}  # the file and its datasets while a pass reads

    @contextmanager
    def opened() -> Iterator[None]:
        # One open for every pass under way (an open per slice and dataset was 40 % of an
        # 800 MB read), with a chunk cache that holds each dataset's current chunk: a chunk a
        # slice ends in is read from the file once, whatever the slices' length.
        if not held["passes"]:
            try:
                file = h5py.File(path, "r", rdcc_nbytes=cache_bytes)
                held.update(file=file, datasets={name: file[group_name][name] for name in shapes})
            except _H5_ERRORS as err:
                raise FormatError(f"{path} is not a readable {kind} file ({detail(err)}): is "
                                  "it truncated? Save it again.") from err
        held["passes"] += 1
        try:
            yield
        finally:
            held["passes"] -= 1
            if not held["passes"]:
                held.pop("datasets")
                held.pop("file").close()

    def taker(name: str) -> Callable[[tuple[slice, ...]], np.ndarray]:
        def take(index: tuple[slice, ...]) -> np.ndarray:
            try:
                with opened():
                    return np.asarray(held["datasets"][name][index])
            except _H5_ERRORS as err:
                raise FormatError(f"{path}: {kind} dataset {name} unreadable "
                                  f"({detail(err)}): is the file truncated?") from err
        return take

    def filler(name: str) -> Callable[[tuple[slice | int, ...], np.ndarray], None]:
        def fill(index: tuple[slice | int, ...], out: np.ndarray) -> None:
            try:  # HDF5 converts the dataset's type to float64 as it reads
                with opened():
                    held["datasets"][name].read_direct(out, index)
            except _H5_ERRORS as err:
                raise FormatError(f"{path}: {kind} dataset {name} unreadable "
                                  f"({detail(err)}): is the file truncated?") from err
        return fill

    arrays = [a for name, shape in shapes.items()
              if (a := _sample_view(name, shape, taker(name), filler(name))) is not None]
    prefix = "" if group_name == "/" else f"{group_name.strip('/')}/"
    return _array_tables(path, arrays, columns, prefix, opened)


# ---------------------------------------------------------------------------------------------
# One recording from the tables of one or more files

def recording(tables: Sequence[Table], *, source: str, rate_hz: float | None = None,
              sensors: Sequence[str] | None = None,
              units: Mapping[str, str] | None = None) -> Recording:
    """Make one Recording of some tables: the first triad's time base, the others paired to it.

    Parameters
    ----------
    tables : sequence of Table
        From one file or a folder of them.
    source : str
        The recording's name in messages (the path).
    rate_hz : float, optional
        Sample rate of tables without time stamps.
    sensors : sequence of str, optional
        Keep only those triads (the others are not read).
    units : Mapping of str to str, optional
        Triad -> raw unit (``auto`` ignored); otherwise the one its names state, with the
        notes a CSV's are given.

    Returns
    -------
    Recording
        Time in seconds and each triad shape (N, 3) in raw units, streamed chunk by chunk; a
        triad on another time base interpolated linearly onto the first one's.
    """
    tables = _kept(tables, sensors, source)
    held = {name for table in tables for name in table.where}
    given = {name: unit for name, unit in (units or {}).items()
             if unit != "auto" and name in held}
    named_units: dict[str, str] = {}
    notes: list[str] = []
    for table in tables:
        if table.named is not None:
            named = replace(table.named, units={n: u for n, u in table.named.units.items()
                                                if n in table.where})
            named_units.update(named.raw_units)
            notes += [*named.notes, *unit_notes(named, given)]
    order = [n for n in TRIADS if any(n in table.where for table in tables)]
    base = next(table for table in tables if order[0] in table.where)
    others = [table for table in tables if table is not base]
    if others and not all(table.timed for table in tables):
        untimed = next(table for table in tables if not table.timed)
        raise FormatError(f"{untimed.path}: {', '.join(untimed.where)} has no time stamps to "
                          f"pair it with the other triads: read it alone with "
                          f"{option('sensors')}.")
    if rate_hz is not None:
        check_rate(rate_hz)
        if base.timed:
            raise InputError(f"{source} has time stamps: {option('rate')} is only for logs "
                             "without them.")
    time = "column" if base.timed else "rate" if rate_hz is not None else "index"

    def read(rows: int) -> Iterator[Chunk]:
        pairs = [_Paired(table) for table in others]
        row, last_t = 0, -np.inf
        for t, triads in base.read(rows):
            n = len(next(iter(triads.values())))
            if t is not None:
                _check(t[:, None], base.path, "t", row)
                if len(t) and t[0] < last_t or np.any(np.diff(t) < 0):
                    back = int(np.argmax(np.diff(np.concatenate([[last_t], t])) < 0))
                    raise FormatError(f"{base.path}: time goes back at sample {row + back} "
                                      f"(t = {t[back]:g} s): sort the log or split it.")
                if n:
                    last_t = t[-1]
            for name, values in triads.items():
                _check(values, base.path, name, row)
            if pairs:
                assert t is not None
                keep = np.ones(n, dtype=bool)
                for pair in pairs:
                    paired, inside = pair.at(t)
                    keep &= inside
                    triads.update(paired)
                if not keep.all():
                    t = t[keep]
                    triads = {k: v[keep] for k, v in triads.items()}
            if t is None:
                t = np.arange(row, row + n, dtype=float)
                if rate_hz is not None:
                    t = t / rate_hz
            row += n
            if len(t):
                yield Chunk(t=t, triads={name: triads[name] for name in order})
        if row == 0:
            raise FormatError(f"{source} holds no samples: record a log first.")

    return Recording(source=source, triads=tuple(order), time=time, rate_hz=rate_hz,
                     notes=tuple(notes), units={**named_units, **given}, _read=read)


def _kept(tables: Sequence[Table], sensors: Sequence[str] | None, source: str) -> list[Table]:
    seen: dict[str, Table] = {}
    for table in tables:
        for name in table.where:
            if name in seen:
                raise FormatError(f"{source}: {name} is held twice ({seen[name].path.name}: "
                                  f"{seen[name].where[name]}; {table.path.name}: "
                                  f"{table.where[name]}): keep one file.")
            seen[name] = table
    if sensors is None:
        return list(tables)
    missing = [name for name in sensors if name not in seen]
    if missing:
        raise InputError(f"{source} has no {', '.join(missing)} (it holds "
                         f"{', '.join(seen) or 'no triad'}).")
    kept = []
    for table in tables:
        where = {n: w for n, w in table.where.items() if n in sensors}
        if where:
            kept.append(Table(path=table.path, where=where, count=table.count, timed=table.timed,
                              read=_only(table.read, tuple(where)), named=table.named))
    return kept


def _only(read: Callable[[int], Iterator[Block]],
          names: tuple[str, ...]) -> Callable[[int], Iterator[Block]]:
    def only(rows: int) -> Iterator[Block]:
        for t, triads in read(rows):
            yield t, {n: triads[n] for n in names}
    return only


class _Paired:
    """A table on its own time base, linearly interpolated onto the base's time stamps.

    The stamps stream by: only the samples around the current chunk are held.
    """

    def __init__(self, table: Table) -> None:
        self.table = table
        self.blocks = table.read(CHUNK_ROWS)
        self.t = np.empty(0)
        self.values: dict[str, np.ndarray] = {n: np.empty((0, 3)) for n in table.where}
        self.row = 0  # samples of the table read so far
        self.done = False

    def _extend(self) -> None:
        block = next(self.blocks, None)
        if block is None:
            self.done = True
            return
        t, triads = block
        assert t is not None
        _check(t[:, None], self.table.path, "t", self.row)
        if np.any(np.diff(np.concatenate([self.t[-1:], t])) < 0):
            raise FormatError(f"{self.table.path}: time goes back near sample {self.row}: "
                              "sort the log or split it.")
        for name, values in triads.items():
            _check(values, self.table.path, name, self.row)
            self.values[name] = np.concatenate([self.values[name], values])
        self.t = np.concatenate([self.t, t])
        self.row += len(t)

    def at(self, t: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Values at ``t`` and where they are inside the table's span (not extrapolated)."""
        while not self.done and (len(self.t) == 0 or self.t[-1] < t[-1]):
            self._extend()
        inside = (t >= self.t[0]) & (t <= self.t[-1]) if len(self.t) else np.zeros(len(t), bool)
        values = {name: np.column_stack([np.interp(t, self.t, v[:, k]) for k in range(3)])
                  if len(self.t) else np.zeros((len(t), 3))
                  for name, v in self.values.items()}
        # Keep the last sample before the chunk's end: the next chunk interpolates from it.
        drop = max(0, int(np.searchsorted(self.t, t[-1], side="right")) - 1) if len(t) else 0
        self.t = self.t[drop:]
        self.values = {name: v[drop:] for name, v in self.values.items()}
        return values, inside


def _check(values: np.ndarray, path: Path, name: str, row: int) -> None:
    """Refuse NaN, infinite and absurd values, naming the sample."""
    # min and max pass over the values without a temporary (|values| made one); a NaN
    # makes both NaN, which fails the test.
    if not values.size or (values.max() <= MAX_ABS_VALUE and values.min() >= -MAX_ABS_VALUE):
        return
    bad = int(np.argmax(~np.all(np.abs(values) <= MAX_ABS_VALUE, axis=1)))
    raise FormatError(f"{path}: {name} at sample {row + bad} is NaN, infinite or beyond "
                      f"{MAX_ABS_VALUE:g}: remove or repair such samples.")
