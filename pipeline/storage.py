"""Sessions and outputs at the URL of an object store (``s3://``, ``gs://``, ``file://``, any fsspec
protocol), beside local paths.

A local path (no ``scheme://``) goes through ``os`` and ``pathlib`` as it always has: nothing here
is imported for it beyond :func:`is_url`, and fsspec is never loaded. A URL goes through fsspec
(``s3fs`` for S3, ``gcsfs`` for Google Cloud Storage), with the credentials and settings each store
takes from its usual environment and configuration files (``AWS_PROFILE``, ``AWS_ACCESS_KEY_ID``,
``AWS_ENDPOINT_URL``, ``~/.aws/``; ``GOOGLE_APPLICATION_CREDENTIALS``; fsspec's own
``FSSPEC_<PROTOCOL>_<OPTION>`` variables): none is ever taken on the command line.

Sessions are never copied folder-wise: the batch lists the keys below the input URL, and each job
downloads its one session to a local temporary file (the reader memory-maps local files), reads it
and removes it (:func:`local_copy`).

Outputs are written atomically: to a temporary key beside the target, named as a local temporary
file is (``.<name>.<pid>.<token>.tmp``, see :mod:`imulog.schemas.files`; no ``*.parquet`` glob
matches it), then moved onto it (S3, GCS: a server-side copy, then the temporary is deleted;
``file://``: a rename), so that a reader sees the old object or the whole new one, never a part.
One run at a time writes into an output URL: a temporary key found when a run starts, or by the
job that rewrites its folder (the retry of a job whose worker died), is a leftover of a writer
that is gone, and is removed.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any, BinaryIO, TypeGuard, TypeVar

from imulog.pipeline.errors import OutputError, PipelineError
from imulog.schemas import files
from imulog.schemas.errors import SessionFileError

if TYPE_CHECKING:
    import pyarrow as pa
    from fsspec import AbstractFileSystem

#: Packages that bring a protocol to fsspec, and how to install them.
_PACKAGES = {
    "s3": ("s3fs", "pip install 'imulog[fleet]'"),
    "s3a": ("s3fs", "pip install 'imulog[fleet]'"),
    "gs": ("gcsfs", "pip install gcsfs"),
    "gcs": ("gcsfs", "pip install gcsfs"),
    "az": ("adlfs", "pip install adlfs"),
    "abfs": ("adlfs", "pip install adlfs"),
}
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")
#: "size:version" of the sessions seen by :func:`find_sessions` (the listing gives them free).
_stats: dict[str, str] = {}


class StorageError(PipelineError):
    """A URL that cannot be used: names it and what is wrong (a missing package, no such bucket,
    no credentials, an unknown protocol)."""


def is_url(path: object) -> TypeGuard[str | StorePath]:
    """Whether ``path`` is the URL of a store (``scheme://...``) rather than a local path. A
    :class:`pathlib.Path` is always local."""
    return isinstance(path, StorePath) or (isinstance(path, str) and bool(_URL.match(path)))


_Local = TypeVar("_Local", bound="str | Path")


def local_path(path: _Local | StorePath) -> _Local:
    """``path`` itself (the same object: a string stays that string), where the caller has ruled
    out a URL: typed as the local path it is.

    Raises:
        TypeError: ``path`` is a URL after all (a :class:`StorePath` or a ``scheme://`` string).
    """
    if isinstance(path, StorePath) or is_url(path):
        raise TypeError(f"a local path was expected, not the URL {str(path)!r}")
    return path


class StorePath:
    """A URL with the few pathlib operations the runner uses on folders and files (``/``,
    ``name``, ``parent``, ``suffix``, ``stem``, ``with_name``). It has no ``__fspath__``: ``os``
    functions refuse it instead of reading a local path of the same spelling."""

    __slots__ = ("url",)

    def __init__(self, url: str) -> None:
        scheme, _, rest = str(url).partition("://")
        self.url = f"{scheme}://{rest.rstrip('/') or rest}"

    def __truediv__(self, part: str | PurePosixPath) -> StorePath:
        return StorePath(f"{self.url}/{str(part).strip('/')}")

    def __str__(self) -> str:
        return self.url

    def __repr__(self) -> str:
        return f"StorePath({self.url!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, StorePath) and other.url == self.url

    def __hash__(self) -> int:
        return hash(self.url)

    @property
    def _split(self) -> tuple[str, str]:
        scheme, _, rest = self.url.partition("://")
        head, _, name = rest.rpartition("/")
        return f"{scheme}://{head}", name

    @property
    def name(self) -> str:
        return self._split[1]

    @property
    def parent(self) -> StorePath:
        return StorePath(self._split[0])

    @property
    def suffix(self) -> str:
        return PurePosixPath(self.name).suffix

    @property
    def stem(self) -> str:
        return PurePosixPath(self.name).stem

    def with_name(self, name: str) -> StorePath:
        return self.parent / name

    def resolve(self) -> StorePath:
        return self


def as_path(path: str | os.PathLike[str] | StorePath) -> Path | StorePath:
    """A folder or file as the runner joins it: a :class:`StorePath` for a URL, else a
    :class:`pathlib.Path` (exactly as before)."""
    if isinstance(path, StorePath):
        return path
    if is_url(path):
        return StorePath(str(path))
    return Path(path)


def _error_types() -> tuple[type[BaseException], ...]:
    """What a store's client raises when it cannot do something: OSError (fsspec's mapping of
    most errors), and the errors of the credential chains, which are not OSErrors."""
    types: list[type[BaseException]] = [OSError, ValueError]
    with contextlib.suppress(ImportError):
        from botocore.exceptions import BotoCoreError

        types.append(BotoCoreError)
    with contextlib.suppress(ImportError):
        from google.auth.exceptions import GoogleAuthError  # type: ignore[import-not-found]

        types.append(GoogleAuthError)
    return tuple(types)


def _why(err: BaseException) -> str:
    text = getattr(err, "strerror", None) or str(err) or type(err).__name__
    return " ".join(text.split())


def filesystem(url: str | StorePath) -> tuple[AbstractFileSystem, str]:
    """The fsspec filesystem of ``url`` and the path within it (listings not cached: a batch
    writes while it lists).

    Raises:
        StorageError: fsspec, or the package of the protocol, is not installed; the protocol is
            unknown.
    """
    url = str(url)
    scheme = url.partition("://")[0].lower()
    try:
        import fsspec
    except ImportError:
        raise StorageError(
            url, "reading or writing URLs needs fsspec: pip install 'imulog[fleet]'"
        ) from None
    try:
        return fsspec.core.url_to_fs(url, use_listings_cache=False)
    except ImportError:
        package, how = _PACKAGES.get(scheme, (f"the fsspec backend of {scheme}://", "see fsspec"))
        raise StorageError(url, f"{scheme}:// URLs need {package}: {how}") from None
    except ValueError as err:
        raise StorageError(url, f"unknown or unusable URL ({_why(err)})") from None


def _is_local_fs(fs: AbstractFileSystem) -> bool:
    protocols = (fs.protocol,) if isinstance(fs.protocol, str) else fs.protocol
    return "file" in protocols or "local" in protocols


# ---- sessions ------------------------------------------------------------------------------------
def _stat_text(info: dict[str, Any]) -> str:
    """``"size:version"`` from a store's listing: its ETag or generation when it has one (the
    same object, byte for byte), else its modification time."""
    for key in ("ETag", "etag", "generation", "md5Hash", "mtime", "LastModified", "updated"):
        value = info.get(key)
        if value is not None:
            return f"{info.get('size')}:{value}"
    return f"{info.get('size')}:"


def find_sessions(
    url: str, out_dir: str | os.PathLike[str] | StorePath | None = None
) -> list[tuple[str, str]]:
    """``(url, drive_id)`` of every ``*.mcap`` below the folder (prefix) ``url``, or the object
    itself, sorted; as :func:`imulog.pipeline.discover.discover` does for a local folder. Keys
    inside ``out_dir`` are skipped. One listing; the size and version of each session are kept
    for :func:`file_stat`.

    Raises:
        PipelineError: nothing is at ``url``; StorageError: the store cannot be listed.
    """
    fs, root = filesystem(url)
    base = url.rstrip("/")
    out = str(out_dir).rstrip("/") + "/" if out_dir is not None and is_url(out_dir) else None
    try:
        listing = fs.find(root, detail=True)
        if not listing and not fs.exists(root):
            raise PipelineError(url, "no such folder (nothing at this URL)")
    except FileNotFoundError as err:
        raise PipelineError(url, f"no such folder ({_why(err)})") from None
    except _error_types() as err:
        raise StorageError(url, f"cannot list ({_why(err)})") from None
    root = root.rstrip("/")
    if list(listing) == [root]:  # the URL is one object
        _stats[base] = _stat_text(listing[root])
        return [(base, PurePosixPath(root).stem)]
    found = []
    for key, info in listing.items():
        if not key.endswith(".mcap") or info.get("type", "file") != "file":
            continue
        rel = key[len(root) :].lstrip("/")
        where = f"{base}/{rel}"
        if out is not None and where.startswith(out):
            continue
        _stats[where] = _stat_text(info)
        found.append((where, rel[: -len(".mcap")]))
    return sorted(found)


def file_stat(url: str) -> str:
    """``"size:version"`` of an object (its ETag, generation or modification time): what says
    it is unchanged without reading it. The listing of :func:`find_sessions` answers when it saw
    the object.

    Raises:
        OSError: it is not there or cannot be looked at.
    """
    if url in _stats:
        return _stats[url]
    fs, path = filesystem(url)
    try:
        return _stat_text(fs.info(path))
    except OSError:
        raise
    except _error_types() as err:
        raise OSError(f"{url}: {_why(err)}") from err


def _download(url: str) -> str:
    """The object at ``url`` in a new local temporary file (``$TMPDIR``); its path.

    Raises:
        SessionFileError: it cannot be downloaded.
    """
    fs, path = filesystem(url)
    _remove_orphans()
    fd, tmp = tempfile.mkstemp(prefix=f"imulog-{os.getpid()}-", suffix=PurePosixPath(path).suffix)
    os.close(fd)
    try:
        fs.get_file(path, tmp)
    except FileNotFoundError:
        os.unlink(tmp)
        raise SessionFileError(url, "no such object") from None
    except _error_types() as err:
        os.unlink(tmp)
        raise SessionFileError(url, f"cannot download ({_why(err)})") from None
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def _remove_orphans() -> None:
    """Remove the temporary sessions of processes that are gone (a worker killed mid-job)."""
    for tmp in Path(tempfile.gettempdir()).glob("imulog-*-*"):
        pid = tmp.name.split("-")[1]
        if pid.isdigit() and int(pid) != os.getpid() and not files.process_alive(int(pid)):
            with contextlib.suppress(OSError):
                tmp.unlink()


@contextlib.contextmanager
def local_copy(path: str) -> Iterator[str]:
    """A local file with the content of ``path``: ``path`` itself when it is local; for a URL, a
    temporary copy, removed when the block ends. A :class:`SessionFileError` the block raises
    about the copy names the URL instead.

    Raises:
        SessionFileError: the URL cannot be downloaded.
    """
    if not is_url(path):
        yield path
        return
    tmp = _download(path)
    try:
        yield tmp
    except SessionFileError as err:
        raise SessionFileError(path, err.reason.replace(tmp, path)) from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


# ---- outputs -------------------------------------------------------------------------------------
def check_writable(url: str | StorePath) -> None:
    """Make sure outputs can be written below ``url`` before a run starts: a local folder
    (``file://``) is made; in an object store a small probe is written and deleted (which checks
    the bucket, the credentials and the permission at once).

    Raises:
        OutputError: nothing can be written there.
    """
    fs, path = filesystem(url)
    try:
        if _is_local_fs(fs):
            fs.makedirs(path, exist_ok=True)
            return
        probe = f"{path.rstrip('/')}/.imulog-probe-{uuid.uuid4().hex}{files.TEMP_SUFFIX}"
        fs.pipe_file(probe, b"")
        fs.rm_file(probe)
    except _error_types() as err:
        raise OutputError(str(url), f"cannot write there ({_why(err)})") from None


def atomic_write(url: str | StorePath, write: Callable[[BinaryIO], None]) -> None:
    """Call ``write(f)`` on a temporary key beside ``url``, then move it onto ``url``.

    Raises:
        OutputError: ``url`` cannot be written (the message names ``url``, not the temporary).
    """
    fs, path = filesystem(url)
    head, _, name = path.rpartition("/")
    tmp = f"{head}/{files.temp_name(name)}"
    try:
        if _is_local_fs(fs):
            fs.makedirs(head, exist_ok=True)
        with fs.open(tmp, "wb") as f:
            write(f)
        fs.mv(tmp, path)
    except _error_types() as err:
        with contextlib.suppress(*_error_types()):
            fs.rm_file(tmp)
        raise OutputError(str(url), f"cannot write ({_why(err).replace(tmp, path)})") from None


def read_table(url: str | StorePath) -> pa.Table:
    """An existing output, read back.

    Raises:
        OutputError: it is missing or not readable Parquet.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    fs, path = filesystem(url)
    try:
        with fs.open(path, "rb") as f:
            return pq.read_table(f)
    except (*_error_types(), pa.ArrowException) as err:
        raise OutputError(str(url), f"cannot read the existing output ({_why(err)})") from None


#: Bytes fetched from the end of a Parquet object for its footer (most of ours fit; a larger
#: footer costs a second request).
_TAIL = 1 << 16


def read_metadata(url: str | StorePath) -> dict[str, str] | None:
    """The key-value metadata of a Parquet object (from its footer: one ranged request for the
    last 64 KiB), or ``None`` when it is missing or not readable Parquet."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fs, path = filesystem(url)
    try:
        tail = fs.cat_file(path, start=-_TAIL)
        if len(tail) < 12 or tail[-4:] != b"PAR1":
            return None
        footer = int.from_bytes(tail[-8:-4], "little") + 8
        if footer > len(tail):
            size = fs.info(path)["size"]
            tail = fs.cat_file(path, start=max(size - footer, 0))
        schema = pq.read_schema(pa.BufferReader(b"PAR1" + tail[-footer:]))
    except (*_error_types(), pa.ArrowException):
        return None
    return {k.decode(): v.decode() for k, v in (schema.metadata or {}).items()}


def remove_temporaries(url: str | StorePath, recursive: bool = False) -> None:
    """Delete the temporary keys (``.*.tmp``) left in the folder ``url`` (and below it, with
    ``recursive``) by a writer that is gone: one run writes at a time, and each folder is written
    by one job at a time."""
    fs, path = filesystem(url)
    with contextlib.suppress(*_error_types()):
        names = fs.find(path) if recursive else fs.ls(path, detail=False)
        stale = [n for n in names if files.is_temporary(n.rstrip("/").rpartition("/")[2])]
        if stale:
            fs.rm(stale)


def remove(url: str | StorePath) -> None:
    """Delete one object if it is there."""
    fs, path = filesystem(url)
    with contextlib.suppress(*_error_types()):
        fs.rm_file(path)


def list_files(url: str | StorePath) -> list[str]:
    """The paths of every object below the folder ``url``, relative to it (none when there is
    nothing).

    Raises:
        StorageError: the store cannot be listed.
    """
    fs, path = filesystem(url)
    root = path.rstrip("/")
    try:
        return [key[len(root) :].lstrip("/") for key in fs.find(root)]
    except FileNotFoundError:
        return []
    except _error_types() as err:
        raise StorageError(str(url), f"cannot list ({_why(err)})") from None
