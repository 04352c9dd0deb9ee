"""The dataset CSV: the labelled samples of self-supervised collection (paper 000 section 2). A public contract.

File format
-----------
UTF-8 text, ``\\n`` line ends, a header row then one sample per row, exactly these 31 columns::

    t_s,x_m,y_m,theta_rad,S1,...,S16,V1,...,V8,ir,d_raw_m,d_m

- ``t_s`` the snapshot's time stamp (seconds, the runtime clock), ``x_m, y_m, theta_rad`` its odometry pose.
- ``S1``…``S16`` sonar ranges in metres, clockwise around the ring from the sonar 78.75° left of the heading
  (S4 11.25° left, S5 11.25° right, S1…S8 the frontal eight; see :mod:`drivers.geometry`). No echo is
  recorded as the clipped maximum (6 m), not as an empty cell.
- ``V1``…``V8`` visual-sonar heights in [0, 1], left to right (V4, V5 central).
- ``ir`` 1…8: the frontal infrared that stopped the robot (I1 leftmost), i.e. the impact angle.
- ``d_raw_m`` odometry distance to the wall; ``d_m`` the same after the tangent correction (section 5.1).
- A missing modality (or a single missing reading) is an empty cell. ``t_s``, the pose, ``d_raw_m`` and
  ``d_m`` are always present; ``ir`` may be empty when unknown.

Floats are written with Python's shortest round-trip ``repr``, so reading a file gives back exactly the
values written.

Durability and restarts (:class:`DatasetWriter`)
------------------------------------------------
- Rows are appended one *run* at a time: :meth:`DatasetWriter.append_run` writes whole rows in one write,
  then ``flush`` + ``os.fsync``. A collector that buffers a run in memory and appends it when the run
  ends therefore loses at most the run in flight when it crashes or is killed.
- If the process dies *during* that write, the file may end with a partial line. Opening it again with a
  :class:`DatasetWriter` truncates the file back to its last newline (logged as a warning), so the file
  never keeps a partial row. (Complete rows of the interrupted batch that reached the disk before the
  crash are kept; the window is one ``write`` call.)
- Deduplication key: the exact text of a row. Every field — time stamp, pose, all readings — is part of
  it, so two different samples never collide, while a sample sent again (a remote collector receiving a
  republished sample, a restarted collector re-appending a run it had already written) produces the
  very same text and is skipped. The keys are rebuilt from the file itself when it is opened, so they
  can never disagree with it (no sidecar to lose or to get ahead of the data). Rows written by another
  tool with a different float format are not recognised as duplicates of ours.
- An exclusive ``flock`` guards the file: a second writer on the same file fails loudly.
- A file whose header differs from the contract is refused, naming the columns that differ.
"""

from __future__ import annotations

import csv
import fcntl
import hashlib
import logging
import math
import numbers
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np
import numpy.typing as npt

from drivers import geometry

logger = logging.getLogger(__name__)

N_SONAR_COLUMNS = geometry.N_SONARS
N_VISUAL_COLUMNS = geometry.N_VSONAR
SONAR_COLUMNS: tuple[str, ...] = tuple(f"S{i}" for i in range(1, N_SONAR_COLUMNS + 1))
VISUAL_COLUMNS: tuple[str, ...] = tuple(f"V{i}" for i in range(1, N_VISUAL_COLUMNS + 1))
COLUMNS: tuple[str, ...] = (
    "t_s", "x_m", "y_m", "theta_rad", *SONAR_COLUMNS, *VISUAL_COLUMNS, "ir", "d_raw_m", "d_m",
)
HEADER_LINE = ",".join(COLUMNS)
N_FRONTAL_IR = 8


class DatasetError(ValueError):
    """A dataset file or sample that breaks the contract; names the file and line when there is one."""

    def __init__(self, message: str, *, path: str | os.PathLike[str] | None = None, line: int | None = None) -> None:
        where = ""
        if path is not None:
            where = f"{os.fspath(path)}"
            if line is not None:
                where += f", line {line}"
            where += ": "
        super().__init__(where + message)
        self.path = None if path is None else Path(path)
        self.line = line


def _nan_tuple(n: int) -> tuple[float, ...]:
    return (math.nan,) * n


@dataclass(frozen=True, slots=True)
class Sample:
    """One labelled snapshot. ``sonar_m`` is in dataset order S1…S16, ``vsonar`` V1…V8; NaN = missing.

    Construction normalises numpy scalars and sequences to floats / tuples, checks the contract and raises
    :class:`DatasetError` naming the bad field. Use :meth:`from_ring` for ring-ordered sonar arrays.
    """

    t_s: float
    x_m: float
    y_m: float
    theta_rad: float
    sonar_m: tuple[float, ...]
    vsonar: tuple[float, ...]
    ir: int | None
    d_raw_m: float
    d_m: float

    def __post_init__(self) -> None:
        # Normalise numpy scalars / arrays / lists to plain floats, ints and tuples (hashable, exact repr).
        try:
            for name in ("t_s", "x_m", "y_m", "theta_rad", "d_raw_m", "d_m"):
                object.__setattr__(self, name, float(getattr(self, name)))
            object.__setattr__(self, "sonar_m", tuple(float(v) for v in self.sonar_m))
            object.__setattr__(self, "vsonar", tuple(float(v) for v in self.vsonar))
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"sample fields must be numbers: {exc}") from None
        if isinstance(self.ir, numbers.Integral) and not isinstance(self.ir, bool):
            object.__setattr__(self, "ir", int(self.ir))
        for name in ("t_s", "x_m", "y_m", "theta_rad", "d_raw_m", "d_m"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise DatasetError(f"{name} must be a finite number, got {value!r}")
        if self.d_raw_m < 0 or self.d_m < 0:
            raise DatasetError(f"distances must be >= 0, got d_raw_m={self.d_raw_m!r}, d_m={self.d_m!r}")
        if len(self.sonar_m) != N_SONAR_COLUMNS:
            raise DatasetError(f"sonar_m needs {N_SONAR_COLUMNS} values (S1..S16), got {len(self.sonar_m)}")
        if len(self.vsonar) != N_VISUAL_COLUMNS:
            raise DatasetError(f"vsonar needs {N_VISUAL_COLUMNS} values (V1..V8), got {len(self.vsonar)}")
        for col, value in zip(SONAR_COLUMNS, self.sonar_m, strict=True):
            if not math.isnan(value) and not (math.isfinite(value) and value >= 0):
                raise DatasetError(f"{col} must be a range >= 0 m or NaN (missing), got {value!r}")
        for col, value in zip(VISUAL_COLUMNS, self.vsonar, strict=True):
            if not math.isnan(value) and not 0.0 <= value <= 1.0:
                raise DatasetError(f"{col} must be in [0, 1] or NaN (missing), got {value!r}")
        if self.ir is not None and not (isinstance(self.ir, int) and 1 <= self.ir <= N_FRONTAL_IR):
            raise DatasetError(f"ir must be a frontal IR number 1..{N_FRONTAL_IR} or None, got {self.ir!r}")

    @classmethod
    def from_ring(
        cls,
        *,
        t_s: float,
        x_m: float,
        y_m: float,
        theta_rad: float,
        sonar_ring_m: npt.ArrayLike | None,
        vsonar: npt.ArrayLike | None,
        ir: int | None,
        d_raw_m: float,
        d_m: float,
    ) -> Sample:
        """Build a sample from ring-ordered sonar (:mod:`drivers.geometry` ring order; None = no sonar scan)."""
        if sonar_ring_m is None:
            sonar = _nan_tuple(N_SONAR_COLUMNS)
        else:
            sonar = tuple(float(v) for v in geometry.ring_to_dataset_order(sonar_ring_m))
        if vsonar is None:
            visual = _nan_tuple(N_VISUAL_COLUMNS)
        else:
            visual = tuple(float(v) for v in np.asarray(vsonar, dtype=np.float64).ravel())
        return cls(float(t_s), float(x_m), float(y_m), float(theta_rad), sonar, visual,
                   None if ir is None else int(ir), float(d_raw_m), float(d_m))

    @property
    def sonar_ring_m(self) -> npt.NDArray[np.float64]:
        """The sonar readings back in ring order (NaN = missing)."""
        return geometry.dataset_to_ring_order(np.asarray(self.sonar_m, dtype=np.float64))

    def to_row(self) -> str:
        """The sample's CSV row (no line end); the dedup key of :class:`DatasetWriter`."""
        fields = [_fmt(self.t_s), _fmt(self.x_m), _fmt(self.y_m), _fmt(self.theta_rad)]
        fields += [_fmt(v) for v in self.sonar_m]
        fields += [_fmt(v) for v in self.vsonar]
        fields.append("" if self.ir is None else str(self.ir))
        fields += [_fmt(self.d_raw_m), _fmt(self.d_m)]
        return ",".join(fields)


def _fmt(value: float) -> str:
    """Shortest round-trip text of a float; NaN (missing) is the empty cell."""
    return "" if math.isnan(value) else repr(float(value))


@dataclass(frozen=True, eq=False)
class Dataset:
    """A whole dataset as numpy arrays (n rows). Missing readings are NaN; a missing ``ir`` is 0.

    (No ``==``: comparing arrays element-wise has no single truth value; compare the fields instead.)
    """

    t_s: npt.NDArray[np.float64]          # (n,)
    pose: npt.NDArray[np.float64]         # (n, 3): x_m, y_m, theta_rad
    S: npt.NDArray[np.float64]            # (n, 16) metres, S1..S16
    V: npt.NDArray[np.float64]            # (n, 8) in [0, 1], V1..V8
    ir: npt.NDArray[np.int64]             # (n,) 1..8, 0 = unknown
    d_raw_m: npt.NDArray[np.float64]      # (n,)
    d_m: npt.NDArray[np.float64]          # (n,)
    path: Path | None = None

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def t(self) -> npt.NDArray[np.float64]:
        """Alias of ``t_s``."""
        return self.t_s

    @property
    def d_raw(self) -> npt.NDArray[np.float64]:
        """Alias of ``d_raw_m``."""
        return self.d_raw_m

    @property
    def d(self) -> npt.NDArray[np.float64]:
        """Alias of ``d_m``."""
        return self.d_m

    def samples(self) -> Iterator[Sample]:
        """The rows as :class:`Sample` objects."""
        for i in range(len(self)):
            yield Sample(float(self.t_s[i]), float(self.pose[i, 0]), float(self.pose[i, 1]), float(self.pose[i, 2]),
                         tuple(float(v) for v in self.S[i]), tuple(float(v) for v in self.V[i]),
                         int(self.ir[i]) or None, float(self.d_raw_m[i]), float(self.d_m[i]))

    @classmethod
    def from_samples(cls, samples: Iterable[Sample]) -> Dataset:
        """Stack samples into arrays (for tests and in-memory pipelines)."""
        rows = list(samples)
        n = len(rows)
        return cls(
            t_s=np.array([s.t_s for s in rows], dtype=np.float64),
            pose=np.array([(s.x_m, s.y_m, s.theta_rad) for s in rows], dtype=np.float64).reshape(n, 3),
            S=np.array([s.sonar_m for s in rows], dtype=np.float64).reshape(n, N_SONAR_COLUMNS),
            V=np.array([s.vsonar for s in rows], dtype=np.float64).reshape(n, N_VISUAL_COLUMNS),
            ir=np.array([s.ir or 0 for s in rows], dtype=np.int64),
            d_raw_m=np.array([s.d_raw_m for s in rows], dtype=np.float64),
            d_m=np.array([s.d_m for s in rows], dtype=np.float64),
        )


# ---------------------------------------------------------------------------------------------- reading

def _header_problem(found: Sequence[str]) -> str | None:
    """None if ``found`` is the contract's header, else a message naming the columns that differ."""
    if tuple(found) == COLUMNS:
        return None
    missing = [c for c in COLUMNS if c not in found]
    extra = [c for c in found if c not in COLUMNS]
    parts = []
    if missing:
        parts.append(f"missing columns {', '.join(missing)}")
    if extra:
        parts.append(f"unexpected columns {', '.join(repr(c) for c in extra)}")
    if not parts:
        first = next(i for i, (a, b) in enumerate(zip(found, COLUMNS, strict=False)) if a != b)
        parts.append(f"columns out of order: column {first + 1} is {found[first]!r}, expected {COLUMNS[first]!r}")
    return "header does not match the dataset contract: " + "; ".join(parts) + f" (expected: {HEADER_LINE})"


def _float_cell(text: str, column: str, *, required: bool) -> float:
    if text == "":
        if required:
            raise ValueError(f"{column} is empty but required")
        return math.nan
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{column} is not a number: {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{column} must be finite (leave the cell empty for a missing value), got {text!r}")
    return value


def parse_row(fields: Sequence[str]) -> Sample:
    """Parse one row's fields into a :class:`Sample`; raises ``ValueError`` saying what was wrong."""
    if len(fields) != len(COLUMNS):
        raise ValueError(f"expected {len(COLUMNS)} fields, got {len(fields)}")
    t_s, x_m, y_m, theta = (_float_cell(fields[i], COLUMNS[i], required=True) for i in range(4))
    sonar = tuple(_float_cell(fields[4 + i], SONAR_COLUMNS[i], required=False) for i in range(N_SONAR_COLUMNS))
    base = 4 + N_SONAR_COLUMNS
    visual = tuple(_float_cell(fields[base + i], VISUAL_COLUMNS[i], required=False) for i in range(N_VISUAL_COLUMNS))
    ir_text = fields[base + N_VISUAL_COLUMNS]
    ir: int | None = None
    if ir_text != "":
        try:
            ir = int(ir_text)
        except ValueError:
            raise ValueError(f"ir is not an integer 1..8: {ir_text!r}") from None
    d_raw = _float_cell(fields[-2], "d_raw_m", required=True)
    d = _float_cell(fields[-1], "d_m", required=True)
    try:
        return Sample(t_s, x_m, y_m, theta, sonar, visual, ir, d_raw, d)
    except DatasetError as exc:
        raise ValueError(str(exc)) from None


def _iter_rows(path: Path, problems: list[str] | None) -> Iterator[tuple[int, Sample]]:
    """Yield (line number, sample). Raises DatasetError on the first problem unless ``problems`` collects them."""

    def fail(message: str, line: int | None) -> None:
        err = DatasetError(message, path=path, line=line)
        if problems is None:
            raise err
        problems.append(str(err))

    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", path=path) from None
    if text == "":
        fail("empty file: no header row", None)
        return
    partial_hint = ""
    if not text.endswith("\n"):
        partial_hint = (" (the file does not end with a newline: this last row may be a partial write from a "
                        "crash; opening the file with DatasetWriter truncates it)")
        if problems is not None:
            problems.append(str(DatasetError("file does not end with a newline" + partial_hint, path=path,
                                             line=text.count("\n") + 1)))
    # Physical lines == CSV records here: no field may contain a quote, comma or newline.
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    header = next(csv.reader([lines[0]]))
    problem = _header_problem(header)
    if problem is not None:
        fail(problem, 1)
        return
    for line_no, line in enumerate(lines[1:], start=2):
        if line == "":
            fail("empty line", line_no)
            continue
        try:
            sample = parse_row(line.rstrip("\r").split(","))
        except ValueError as exc:
            fail(str(exc) + (partial_hint if line_no == len(lines) else ""), line_no)
            continue
        yield line_no, sample


def read_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read a dataset CSV into arrays; any malformed row raises :class:`DatasetError` with its line number."""
    p = Path(path)
    if not p.is_file():
        raise DatasetError("no such dataset file", path=p)
    samples = [s for _, s in _iter_rows(p, None)]
    ds = Dataset.from_samples(samples)
    return Dataset(ds.t_s, ds.pose, ds.S, ds.V, ds.ir, ds.d_raw_m, ds.d_m, path=p)


def iter_samples(path: str | os.PathLike[str]) -> Iterator[Sample]:
    """Stream a dataset's samples (raises like :func:`read_dataset`)."""
    for _, sample in _iter_rows(Path(path), None):
        yield sample


def validate(path: str | os.PathLike[str], *, max_problems: int = 50) -> list[str]:
    """Check a dataset file and return every problem found (at most ``max_problems``); ``[]`` means valid.

    Beyond what :func:`read_dataset` rejects, duplicate rows are reported too.
    """
    p = Path(path)
    if not p.is_file():
        return [str(DatasetError("no such dataset file", path=p))]
    problems: list[str] = []
    seen: dict[str, int] = {}
    for line_no, sample in _iter_rows(p, problems):
        key = sample.to_row()
        if key in seen:
            problems.append(str(DatasetError(f"duplicate of line {seen[key]}", path=p, line=line_no)))
        else:
            seen[key] = line_no
        if len(problems) >= max_problems:
            break
    return problems[:max_problems]


# ---------------------------------------------------------------------------------------------- writing

def _row_key(row: bytes) -> bytes:
    # 16-byte digest instead of the row text keeps the key set small (100k rows ~ a few MB).
    return hashlib.blake2b(row, digest_size=16).digest()


class DatasetWriter:
    """Append-only, durable writer of a dataset CSV. See the module docstring for the guarantees.

    Usage::

        with DatasetWriter("data.csv") as w:
            w.append_run(samples_of_one_run)   # whole rows, then flush + fsync

    Opening creates the file with its header, or checks the header of an existing file (raises
    :class:`DatasetError` naming the differing columns), truncates a partial last line left by a crash, and
    (with ``dedup=True``) loads the keys of the rows already there. Holds an exclusive lock until closed.
    """

    def __init__(self, path: str | os.PathLike[str], *, dedup: bool = True) -> None:
        self.path = Path(path)
        self.dedup = dedup
        self._keys: set[bytes] = set()
        self.rows_in_file = 0
        self.duplicates_skipped = 0
        self.truncated_bytes = 0
        self._fd: int | None = None
        self._open()

    def _open(self) -> None:
        created = not self.path.exists()
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise DatasetError("already open for writing by another DatasetWriter", path=self.path) from None
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        try:
            self._prepare(created)
        except BaseException:
            self.close()
            raise

    def _prepare(self, created: bool) -> None:
        assert self._fd is not None
        content = self.path.read_bytes()
        if content and not content.endswith(b"\n"):
            keep = content.rfind(b"\n") + 1
            dropped = len(content) - keep
            if keep == 0 and not HEADER_LINE.encode().startswith(content):
                raise DatasetError("file has no complete header line and is not a dataset", path=self.path)
            os.ftruncate(self._fd, keep)
            os.fsync(self._fd)
            logger.warning("%s: truncated a partial last line (%d bytes, line %d) left by an interrupted write",
                           self.path, dropped, content.count(b"\n") + 1)
            self.truncated_bytes = dropped
            content = content[:keep]
        if not content:
            self._write_durably((HEADER_LINE + "\n").encode())
            if created:
                _fsync_dir(self.path.parent)
            return
        lines = content.split(b"\n")[:-1]
        header = lines[0].decode("utf-8", errors="replace").rstrip("\r").split(",")
        problem = _header_problem(header)
        if problem is not None:
            raise DatasetError(problem + " — refusing to append", path=self.path, line=1)
        self.rows_in_file = len(lines) - 1
        if self.dedup:
            self._keys = {_row_key(line) for line in lines[1:]}

    def _write_durably(self, data: bytes) -> None:
        assert self._fd is not None
        view = memoryview(data)
        while view:  # os.write may write less than asked (signals, quotas)
            view = view[os.write(self._fd, view):]
        os.fsync(self._fd)

    def append_run(self, samples: Iterable[Sample]) -> int:
        """Append one run's samples as whole rows, durably (flush + fsync); returns the rows written.

        With ``dedup``, rows already in the file (or repeated within ``samples``) are skipped and counted
        in ``duplicates_skipped``. Raises :class:`DatasetError` if the writer is closed.
        """
        if self._fd is None:
            raise DatasetError("writer is closed", path=self.path)
        rows: list[bytes] = []
        for sample in samples:
            row = sample.to_row().encode()
            if self.dedup:
                key = _row_key(row)
                if key in self._keys:
                    self.duplicates_skipped += 1
                    continue
                self._keys.add(key)
            rows.append(row)
        if rows:
            self._write_durably(b"\n".join(rows) + b"\n")
            self.rows_in_file += len(rows)
        return len(rows)

    def close(self) -> None:
        """Release the lock and close the file; idempotent."""
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    @property
    def closed(self) -> bool:
        return self._fd is None

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _fsync_dir(directory: Path) -> None:
    """Make a newly created file's directory entry durable too."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_dataset(path: str | os.PathLike[str], samples: Iterable[Sample]) -> int:
    """Write (or append to) a dataset in one durable batch; returns the rows written. Convenience for tools."""
    with DatasetWriter(path) as writer:
        return writer.append_run(samples)
