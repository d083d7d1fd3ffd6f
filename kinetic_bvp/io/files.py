"""File output: atomic, strict, and confined to the output folder.

* **Atomic.** Every file is written to a temporary file in the same folder,
  fsynced, renamed over its target, and the folder is fsynced after the rename,
  so nothing half-written survives a kill or a power cut.  A temporary file is
  named ``.NAME.<pid>.XXXXXXXX.tmp`` after the process that writes it:
  :func:`clean_stale_temp_files` removes only those of processes that no longer
  run, never another live run's in-flight files.
* **Strict JSON.** :func:`atomic_write_json` writes non-finite numbers (NaN,
  +-inf) as ``null`` and checks with ``allow_nan=False`` that none slipped through.
* **Confined.** Names that become parts of a path (a case ``name``, a fit point's
  name) obey one rule, :data:`PATH_PART_RULE`, checked by :func:`check_path_part`;
  :func:`confined` resolves a path below the output folder and refuses one that
  would leave it.  :func:`prepare_output_dir` turns a bad ``-o`` into an
  :class:`OutputError` with a one-line message.
"""
from __future__ import annotations

import json
import math
import os
import re
import tempfile
from pathlib import Path


class OutputError(ValueError):
    """An output folder or file that cannot be used; the message says which and why."""


# ---------------------------------------------------------------------------
# Names used as path parts
# ---------------------------------------------------------------------------
PATH_PART_MAX = 64
PATH_PART_RULE = (f"1-{PATH_PART_MAX} characters from letters, digits and _ - . +, starting with a letter or "
                  "a digit, without '..'")
_PATH_PART = re.compile(rf"^[A-Za-z0-9][A-Za-z0-9_.+-]{{0,{PATH_PART_MAX - 1}}}$")


def path_part_problem(value) -> str | None:
    """Why ``value`` cannot be a path part (None if it can): see :data:`PATH_PART_RULE`."""
    if not isinstance(value, str):
        return f"it is a {type(value).__name__}, not a string"
    if not value:
        return "it is empty"
    if len(value) > PATH_PART_MAX:
        return f"it has {len(value)} characters"
    if ".." in value:
        return "it contains '..'"
    if not _PATH_PART.match(value):
        bad = sorted({c for c in value if not (c.isascii() and (c.isalnum() or c in "_.+-"))})
        if bad:
            return "it contains " + ", ".join(repr(c) for c in bad[:5])
        return "it does not start with a letter or a digit"
    return None


def check_path_part(key: str, value, where: str = "") -> str:
    """``value`` if it is a valid path part, else :class:`kinetic_bvp.io.config.CaseError` naming ``key``."""
    why = path_part_problem(value)
    if why is not None:
        from .config import CaseError
        shown = value if not isinstance(value, str) or len(value) <= 80 else value[:77] + "..."
        raise CaseError(f"{where}{key} = {shown!r} cannot name an output folder ({why}): allowed "
                        f"{PATH_PART_RULE}")
    return value


def sanitise_path_part(text: str, fallback: str = "case") -> str:
    """A valid path part made from ``text`` (a file's stem): other characters become '_'."""
    s = re.sub(r"[^A-Za-z0-9_.+-]", "_", str(text))
    s = re.sub(r"\.{2,}", ".", s).lstrip("._+-")[:PATH_PART_MAX]
    return s if path_part_problem(s) is None else fallback


def confined(root, *parts) -> Path:
    """``root/parts...``, refusing (OutputError) a result that does not lie below ``root``."""
    root = Path(root).resolve()
    p = root.joinpath(*[str(x) for x in parts]).resolve()
    if p != root and root not in p.parents:
        raise OutputError(f"refusing to write {p}: it is outside the output folder {root}")
    return p


def prepare_output_dir(path, option: str = "-o") -> Path:
    """Create the output folder (and its parents); a path that is a file, lies below one, or
    cannot be created is an :class:`OutputError` that says so."""
    p = Path(path)
    if str(path) == "":
        raise OutputError(f"{option} is empty: give an output folder")
    try:
        for q in [p, *p.parents]:
            if q.exists() and not q.is_dir():
                where = "is" if q == p else f"lies below {q}, which is"
                raise OutputError(f"{option} {path}: {where} a file, not a folder; give a folder")
        p.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        shown = str(path) if len(str(path)) <= 120 else str(path)[:117] + "..."
        raise OutputError(f"{option} {shown}: cannot create the folder: {err.strerror or err}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {path}: the folder is not writable")
    return p


# ---------------------------------------------------------------------------
# Atomic writers
# ---------------------------------------------------------------------------
def _fsync_dir(folder: Path):
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:          # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:          # pragma: no cover - some file systems refuse
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path, data: bytes):
    """Write to a temporary file in the same folder, fsync, rename over ``path``, fsync the folder."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create the folder {path.parent}: {err.strerror or err}") from None
    if path.is_dir():
        raise OutputError(f"cannot write {path}: a folder of that name exists")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)      # mkstemp creates 0600; give the file the usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path, text: str):
    atomic_write_bytes(path, text.encode("utf-8"))


def strict_json(obj):
    """``obj`` with numpy scalars and arrays as Python numbers and lists, tuples and sets as
    lists, and every non-finite float as None: what JSON can hold without NaN or Infinity."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return [strict_json(v) for v in sorted(obj, key=repr)]
    if np is not None:
        if isinstance(obj, np.ndarray):
            return strict_json(obj.tolist())
        if isinstance(obj, np.generic):
            return strict_json(obj.item())
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (bytes, bytearray)):
        return obj.decode("utf-8", errors="replace")
    return str(obj)


def json_text(obj) -> str:
    """Strict JSON text of ``obj`` (see :func:`strict_json`); ``allow_nan=False`` guards it."""
    return json.dumps(strict_json(obj), indent=2, sort_keys=False, allow_nan=False) + "\n"


def atomic_write_json(path, obj):
    atomic_write_text(path, json_text(obj))


def atomic_savefig(fig, path, **kw):
    """Save a matplotlib figure atomically (PNG)."""
    import io as _io
    buf = _io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", **kw)
    atomic_write_bytes(path, buf.getvalue())


def write_csv(path, header, rows):
    lines = [",".join(header)]
    for r in rows:
        lines.append(",".join(_fmt(v) for v in r))
    atomic_write_text(path, "\n".join(lines) + "\n")


def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _default(o):
    """JSON fallback for hashing (sweep content hashes): numpy to Python, else str."""
    try:
        import numpy as np
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    return str(o)


# ---------------------------------------------------------------------------
# Temporary files of killed runs
# ---------------------------------------------------------------------------
_TMP_NAME = re.compile(r"^\..+\.(\d+)\.[^.]+\.tmp$")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:      # pragma: no cover - someone else's live process
        return True
    return True


def clean_stale_temp_files(folders) -> int:
    """Remove temporary files of :func:`atomic_write_bytes` whose writing process no longer runs
    (left by a killed run); files of live processes, this one's included, are kept."""
    n = 0
    for folder in folders:
        for p in Path(folder).glob(".*.tmp"):
            m = _TMP_NAME.match(p.name)
            if m is None or _alive(int(m.group(1))):
                continue
            try:
                p.unlink()
                n += 1
            except OSError:
                pass
    return n
