"""What produced an output file: settings and versions, stored inside the file itself.

Every file the toolkit writes records the configuration that produced it and the
versions of the package, numpy, scipy and pandas, in the way its format allows:

- CSV: a first line ``# fourier_sac: {...}`` (a JSON object); :func:`read_csv` (or
  ``pandas.read_csv(path, comment="#")``) reads the table past it;
- parquet: the key-value metadata entry ``fourier_sac`` (a JSON string);
- ``.npz``: an entry ``provenance`` holding a JSON string (no pickles);
- JSON: a top-level field ``provenance``.

:func:`read_provenance` reads the record back from any of them.

Examples
--------
>>> import pandas as pd, tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / "t.csv"
>>> write_csv(pd.DataFrame(dict(x=[1, 2])), path, dict(discount=0.9))
>>> read_provenance(path)["settings"]
{'discount': 0.9}
>>> read_csv(path).x.tolist()
[1, 2]
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import numpy as np

from ._version import __version__
from .errors import ValidationError

__all__ = ["provenance", "write_csv", "read_csv", "write_parquet", "read_provenance",
           "first_difference", "csv_header", "CSV_PREFIX"]

#: The first line of every CSV the toolkit writes starts with this.
CSV_PREFIX = "# fourier_sac: "


def _jsonable(obj):
    """Settings as plain JSON: numpy scalars and arrays, paths and tuples converted."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist() if obj.size <= 64 else f"array{obj.shape}"
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    return repr(obj)


def provenance(settings: dict | None = None) -> dict:
    """The record stored with an output: ``settings`` plus the versions that produced it.

    Parameters
    ----------
    settings : dict, optional
        Everything the output depends on (MDP file or generator and seed, sizes,
        discount, temperature, basis, targets, density, ...).

    Returns
    -------
    dict
        ``{"fourier_sac": version, "numpy": ..., "scipy": ..., "pandas": ...,
        "python": ..., "settings": {...}}``, JSON-serialisable.
    """
    import pandas as pd
    import scipy

    return {"fourier_sac": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "pandas": pd.__version__, "python": platform.python_version(),
            "settings": _jsonable(settings or {})}


def csv_header(settings: dict | None = None) -> str:
    """The first line of a CSV output: :data:`CSV_PREFIX` and the record as JSON."""
    return CSV_PREFIX + json.dumps(provenance(settings), sort_keys=True) + "\n"


def write_csv(df, path, settings: dict | None = None, **to_csv) -> None:
    """Write ``df`` to ``path`` as CSV with the provenance line first."""
    with open(path, "w", newline="") as fh:
        fh.write(csv_header(settings))
        df.to_csv(fh, index=False, **to_csv)


def first_difference(stored: dict, current: dict) -> str | None:
    """``"cutoff: 1 there, 2 here"`` for the first setting two records disagree on (None
    when they agree). Readable settings come first: a fingerprint (a value holding
    ``sha1:``, or the key ``config``) names a difference, not what it is.

    Examples
    --------
    >>> first_difference({"mdp": "sha1:ab", "cutoff": 1}, {"mdp": "sha1:cd", "cutoff": 2})
    'cutoff: 1 there, 2 here'
    >>> first_difference({"a": 1}, {"a": 1}) is None
    True
    """
    keys = list(current) + [k for k in stored if k not in current]
    keys.sort(key=lambda k: k == "config" or "sha1:" in str(current.get(k, "")))
    for key in keys:
        there, here = stored.get(key, "<absent>"), current.get(key, "<absent>")
        if there != here:
            return f"{key}: {there!r} there, {here!r} here"
    return None


def read_csv(path, **kwargs):
    """Read a CSV written by :func:`write_csv`; the record is in ``df.attrs["provenance"]``."""
    import pandas as pd

    df = pd.read_csv(path, comment="#", **kwargs)
    record = _csv_record(path)
    if record is not None:
        df.attrs["provenance"] = record
    return df



def read_table(path, columns=(), *, arg: str, what: str, written_by: str):
    """Read a results CSV of this toolkit (:func:`read_csv`), refusing in one line a
    missing file, one that is no CSV and one without ``columns`` (:func:`require_columns`);
    messages start with ``arg`` and call the table ``what`` (``written_by`` says where it
    comes from)."""
    from pathlib import Path

    import pandas as pd

    from .errors import ValidationError

    p = Path(path)
    if not p.is_file():
        raise ValidationError(f"{arg}: {path} does not exist ({what} written by "
                              f"{written_by})")
    try:
        df = read_csv(p)
    except json.JSONDecodeError:
        raise ValidationError(f"{arg}: {path} is not {what} (its first line is not a "
                              "fourier_sac record)") from None
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise ValidationError(f"{arg}: {path} is not {what} ({type(exc).__name__})") from None
    if not isinstance(df.attrs.get("provenance", {}), dict):
        raise ValidationError(f"{arg}: {path} is not {what} (its fourier_sac record is not "
                              "a JSON object)")
    return require_columns(df, columns, arg=arg, path=path, what=what)


def require_columns(df, columns, *, arg: str, path, what: str):
    """``df`` if it has every one of ``columns``, else the one-line refusal naming them."""
    from .errors import ValidationError

    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValidationError(f"{arg}: {path} is not {what} (missing columns "
                              f"{', '.join(missing)})")
    return df

def _csv_record(path) -> dict | None:
    with open(path) as fh:
        first = fh.readline()
    if first.startswith(CSV_PREFIX):
        return json.loads(first[len(CSV_PREFIX):])
    return None


def write_parquet(df, path, settings: dict | None = None) -> None:
    """Write ``df`` to ``path`` as parquet with the record as key-value metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"fourier_sac"] = json.dumps(provenance(settings), sort_keys=True).encode()
    pq.write_table(table.replace_schema_metadata(meta), path)


def read_provenance(path) -> dict | None:
    """The record stored in a CSV, parquet, ``.npz``, JSON or PNG output (``None`` if
    absent; a PNG keeps it in its ``Description`` text chunk).

    Raises
    ------
    ValidationError
        If the file cannot be read as its kind, or its record is not a JSON object.
    """
    path = Path(path)
    try:
        record = _read_record(path)
    except (ValueError, OSError, KeyError, EOFError) as exc:
        # a file of another kind under this name (or a damaged one): say so in one line
        raise ValidationError(f"{path}: cannot read a fourier_sac record "
                              f"({type(exc).__name__})") from None
    if record is not None and not isinstance(record, dict):
        raise ValidationError(f"{path}: its fourier_sac record is not a JSON object")
    return record


def _read_record(path: Path):
    suffix = path.suffix.lower()
    if suffix in (".parquet", ".pq"):
        import pyarrow.parquet as pq

        meta = pq.read_schema(path).metadata or {}
        raw = meta.get(b"fourier_sac")
        return json.loads(raw) if raw is not None else None
    if suffix == ".npz":
        with np.load(path, allow_pickle=False) as f:
            return json.loads(str(f["provenance"])) if "provenance" in f.files else None
    if suffix == ".json":
        return json.loads(path.read_text()).get("provenance")
    if suffix == ".png":
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(path) as im:
                raw = getattr(im, "text", {}).get("Description")
        except UnidentifiedImageError as exc:
            raise ValueError(str(exc)) from None
        return json.loads(raw) if raw is not None else None
    return _csv_record(path)


def append_csv_rows(path, frame, settings: dict | None = None) -> None:
    """Append ``frame`` to the results file ``path`` and flush it to disk (a resumable
    record: the provenance line and the column names are written with the first rows)."""
    import os

    header = not path.exists() or path.stat().st_size == 0
    with open(path, "a") as fh:
        if header:
            fh.write(csv_header(settings))
        frame.to_csv(fh, header=header, index=False)
        fh.flush()
        os.fsync(fh.fileno())

