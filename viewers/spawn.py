"""Where a recording goes: a spawned viewer, an ``.rrd`` file, a running viewer, or rerun's web
viewer; and the check that a viewer window can be opened here at all.

:class:`Target` says where; :class:`Output` opens a :class:`rerun.RecordingStream` to it with the
blueprint as the default (and, for a viewer, the active) layout, and closes it properly: an
``.rrd`` is written under a temporary name and renamed when complete
(:class:`imulog.schemas.files.AtomicFile`), so a failed run never leaves a half-written recording.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, urlsplit

import rerun as rr
import rerun.blueprint as rrb

from imulog.schemas.files import AtomicFile
from imulog.viewers.errors import NoDisplayError, ViewerError

SPAWN, SAVE, CONNECT, SERVE_WEB = "spawn", "save", "connect", "serve-web"
KINDS = (SPAWN, SAVE, CONNECT, SERVE_WEB)
DEFAULT_GRPC_PORT = 9876
DEFAULT_WEB_PORT = 9090
RRD_SUFFIX = ".rrd"
DEFAULT_URL = f"rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy"
#: How long to wait for a viewer to answer on its port (s).
CONNECT_TIMEOUT_S = 2.0
#: Where ``--serve-web`` listens unless told otherwise: this machine only.
LOOPBACK = "127.0.0.1"
#: How long the web viewer's server may take to start listening (s).
SERVE_TIMEOUT_S = 20.0


def is_loopback(address: str) -> bool:
    """Whether ``address`` (an IP or ``localhost``) is reachable from this machine only."""
    import ipaddress

    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Target:
    """Where a recording goes: ``kind`` is ``spawn`` (a new viewer window, or the one already
    listening on ``grpc_port``), ``save`` (the file ``path``), ``connect`` (the viewer at ``url``)
    or ``serve-web`` (rerun's web viewer on ``web_port``, fed from a gRPC server on
    ``grpc_port``). ``overwrite``: a ``save`` may replace an existing ``.rrd``."""

    kind: str = SPAWN
    path: Path | None = None
    url: str = DEFAULT_URL
    grpc_port: int = DEFAULT_GRPC_PORT
    web_port: int = DEFAULT_WEB_PORT
    overwrite: bool = False
    bind: str = LOOPBACK

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == SAVE and self.path is None:
            raise ValueError("a save target needs a path")

    @classmethod
    def save(cls, path: str | Path, overwrite: bool = False) -> Target:
        return cls(SAVE, path=Path(path), overwrite=overwrite)

    @classmethod
    def connect(cls, url: str = DEFAULT_URL) -> Target:
        return cls(CONNECT, url=url)

    @classmethod
    def serve_web(
        cls,
        web_port: int = DEFAULT_WEB_PORT,
        grpc_port: int = DEFAULT_GRPC_PORT,
        bind: str = LOOPBACK,
    ) -> Target:
        """rerun's web viewer and its data server, listening on ``bind`` only (default this
        machine only: 127.0.0.1)."""
        return cls(SERVE_WEB, grpc_port=grpc_port, web_port=web_port, bind=bind)

    @property
    def shared(self) -> bool:
        """Whether a served web viewer can be reached from other machines."""
        return not is_loopback(self.bind)


def display_available(
    environ: Mapping[str, str] | None = None, platform: str | None = None
) -> bool:
    """Whether a viewer window can be opened: on Linux and the BSDs, ``DISPLAY`` or
    ``WAYLAND_DISPLAY`` must be set; macOS and Windows always have a desktop."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform.startswith(("darwin", "win", "cygwin")):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def check(target: Target) -> None:
    """Fail early, before any work, when ``target`` cannot be reached.

    Raises:
        NoDisplayError: a viewer is to be spawned and there is no display.
        ViewerError: the file to save is not an ``.rrd``, is a folder, exists (without
        ``overwrite``), or its folder does not exist or cannot be written.
    """
    if target.kind == SPAWN and not display_available():
        raise NoDisplayError(
            "no display to open the viewer on (neither DISPLAY nor WAYLAND_DISPLAY is set)"
        )
    if target.kind == SAVE:
        assert target.path is not None
        path = target.path
        if path.is_dir():
            raise ViewerError(path, "is a folder; give the .rrd file to write")
        if path.suffix != RRD_SUFFIX:
            raise ViewerError(
                path,
                f"a recording is saved as {RRD_SUFFIX}: give a file name ending in {RRD_SUFFIX}",
            )
        if not path.parent.is_dir():
            raise ViewerError(path, "its folder does not exist")
        if path.exists() and not target.overwrite:
            raise ViewerError(path, "exists; give --force to replace it")
        if not os.access(path.parent, os.W_OK | os.X_OK):
            raise ViewerError(path, f"cannot write (no write permission on {path.parent})")


def _save_reason(err: BaseException) -> str:
    """What rerun's save says is wrong, without the temporary file name it names
    (``Failed to create file: Permission denied (os error 13), path: /x/.a.rrd.123.9f3c.tmp``)."""
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    text = text.split(", path:")[0]
    text = text.removeprefix("Failed to create file: ")
    return re.sub(r"\s*\(os error \d+\)", "", text)


def _listening(host: str, port: int, timeout_s: float = CONNECT_TIMEOUT_S) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def _host_port(url: str) -> tuple[str, int]:
    parts = urlsplit(url)
    if not parts.scheme.startswith("rerun") or parts.hostname is None:
        raise ViewerError(url, "not a rerun viewer URL (rerun+http://HOST:PORT/proxy)")
    default = 443 if parts.scheme == "rerun+https" else DEFAULT_GRPC_PORT
    return parts.hostname, parts.port or default


def web_viewer_url(web_port: int, grpc_url: str, host: str = "localhost") -> str:
    """The address to open in a browser: the web viewer, told where the data is."""
    return f"http://{host}:{web_port}/?url={quote(grpc_url, safe=':/')}"


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """In a child process: be killed when the process that started it dies (Linux)."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG


def _rerun_cli() -> list[str]:
    """The rerun viewer binary itself (as ``python -m rerun_cli`` finds it), so that stopping the
    child stops the server (``python -m rerun`` runs it as a grandchild)."""
    import importlib.util

    path = os.environ.get("RERUN_CLI_PATH")
    if path is None:
        spec = importlib.util.find_spec("rerun_cli")
        if spec is not None and spec.origin:
            folder = Path(spec.origin).parent
            bundled = folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun"
            path = str(bundled if bundled.exists() else folder / "rerun")
            path += ".exe" if sys.platform.startswith("win") and not path.endswith(".exe") else ""
    if path is not None and os.access(path, os.X_OK):
        return [path]
    return [sys.executable, "-m", "rerun"]


def serve_web_process(bind: str, web_port: int, grpc_port: int) -> subprocess.Popen:
    """Start ``rerun --serve-web`` listening on ``bind`` (web viewer on ``web_port``, data on
    ``grpc_port``) and wait until both ports answer.

    Raises:
        ViewerError: it did not start (a port in use, a bad address).
    """
    local = LOOPBACK if bind in ("0.0.0.0", "::", "[::]") else bind.strip("[]")
    for port in (grpc_port, web_port):
        if _listening(local, port, timeout_s=0.5):
            raise ViewerError("web viewer", f"cannot serve: port {port} is in use")
    cmd = [
        *_rerun_cli(),
        "--serve-web",
        "--bind",
        bind.strip("[]"),
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
    ]
    linux = sys.platform.startswith("linux")
    server = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=_die_with_parent if linux else None,
    )  # noqa: PLW1509
    deadline = time.monotonic() + SERVE_TIMEOUT_S
    while time.monotonic() < deadline:
        if server.poll() is not None:
            text = (server.stderr.read() if server.stderr else b"").decode("utf-8", "replace")
            last = next((ln for ln in reversed(text.strip().splitlines()) if ln.strip()), "")
            raise ViewerError("web viewer", f"cannot serve on {bind} ({_plain(last) or 'exited'})")
        if _listening(local, grpc_port, 0.2) and _listening(local, web_port, 0.2):
            return server
        time.sleep(0.1)
    server.kill()
    server.wait()
    raise ViewerError("web viewer", f"cannot serve on {bind}: no answer in {SERVE_TIMEOUT_S:g} s")


def _plain(text: str) -> str:
    """A log line of rerun's without its colour codes."""
    return re.sub(r"\x1b\[[0-9;]*m", "", text).strip()[-200:]


class Output:
    """A recording stream opened to a :class:`Target`, with ``blueprint`` as its layout.

    ``application_id`` groups recordings of one kind in the viewer (it keeps one layout per
    application); ``name`` is the recording's name there. Use as a context manager, or call
    :meth:`close`. ``rec`` is the :class:`rerun.RecordingStream` to log to.

    Raises (on construction):
        NoDisplayError: the viewer cannot be spawned here.
        ViewerError: the viewer at ``target.url`` does not answer.
    """

    def __init__(
        self, target: Target, application_id: str, name: str, blueprint: rrb.Blueprint
    ) -> None:
        check(target)
        self.target = target
        self.blueprint = blueprint
        self.message = ""
        self._file: AtomicFile | None = None
        self._server: subprocess.Popen | None = None
        if target.kind == SAVE:
            assert target.path is not None
            # made here first, so that a folder we may not write to is said in our words (and
            # with the .rrd's name) before rerun holds any data
            try:
                self._file = AtomicFile(target.path)
            except OSError as err:
                raise ViewerError(target.path, f"cannot write ({_save_reason(err)})") from err
        self.rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
        if target.kind == SAVE:
            assert target.path is not None and self._file is not None
            try:
                self.rec.save(self._file.temp, default_blueprint=blueprint)
            except (RuntimeError, OSError) as err:
                self.abort()
                raise ViewerError(target.path, f"cannot write ({_save_reason(err)})") from err
            self.message = f"wrote {target.path} (open it with: rerun {target.path})"
        elif target.kind == SPAWN:
            self._spawn()
        elif target.kind == CONNECT:
            host, port = _host_port(target.url)
            if not _listening(host, port):
                raise ViewerError(
                    target.url,
                    "no rerun viewer answers there (start one with "
                    "`rerun`, or leave out --connect to spawn one)",
                )
            self.rec.connect_grpc(target.url, default_blueprint=blueprint)
            self.rec.send_blueprint(blueprint, make_active=True, make_default=True)
            self.message = f"sent to the viewer at {target.url}"
        else:
            self._serve_web()
        self.rec.send_recording_name(name)

    def _spawn(self) -> None:
        port = self.target.grpc_port
        try:
            # connect=False: rerun would connect (and retry) even when nothing started
            rr.spawn(port=port, connect=False, recording=self.rec)
        except RuntimeError as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise NoDisplayError(f"the viewer could not be started ({first})") from err
        if not _listening("127.0.0.1", port):
            raise NoDisplayError(
                f"the viewer did not start (nothing listens on port {port}; is the display usable?)"
            )
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        self.rec.connect_grpc(url, default_blueprint=self.blueprint)
        self.rec.send_blueprint(self.blueprint, make_active=True, make_default=True)
        self.message = f"sent to the rerun viewer on port {port}"

    def _serve_web(self) -> None:
        """The web viewer and its data server, in a ``rerun --serve-web --bind ADDRESS`` child
        process (the SDK's own servers listen on every interface, and cannot be told not to);
        the recording is sent to it."""
        t = self.target
        self._server = serve_web_process(t.bind, t.web_port, t.grpc_port)
        local = LOOPBACK if t.bind in ("0.0.0.0", "::", "[::]") else t.bind.strip("[]")
        grpc_url = f"rerun+http://{local}:{t.grpc_port}/proxy"
        try:
            self.rec.connect_grpc(grpc_url, default_blueprint=self.blueprint)
            self.rec.send_blueprint(self.blueprint, make_active=True, make_default=True)
        except (RuntimeError, OSError) as err:
            self._stop_server()
            raise ViewerError("web viewer", f"cannot serve ({err})") from err
        shown = (
            "localhost"
            if is_loopback(t.bind)
            else (socket.gethostname() if t.bind in ("0.0.0.0", "::", "[::]") else t.bind)
        )
        url = web_viewer_url(
            t.web_port,
            grpc_url.replace(f"//{local}:", f"//{shown}:") if not is_loopback(t.bind) else grpc_url,
            host=shown,
        )
        self.message = f"serving rerun's web viewer: open {url} in a browser (Ctrl-C stops)"

    def _stop_server(self) -> None:
        server, self._server = self._server, None
        if server is not None and server.poll() is None:
            server.terminate()
            try:
                server.wait(5)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()

    def close(self, *, serve: Callable[[], None] | None = None) -> None:
        """Flush everything; for ``save``, complete the file and move it into place; for
        ``serve-web``, keep serving until ``serve()`` returns (by default: until Ctrl-C)."""
        self.rec.flush()
        if self.target.kind == SERVE_WEB:
            try:
                (serve or wait_for_interrupt)()
                with contextlib.suppress(KeyboardInterrupt):  # rerun re-raises the Ctrl-C
                    self.rec.disconnect()
            finally:
                self._stop_server()
            return
        self.rec.disconnect()
        if self._file is not None:
            file, self._file = self._file, None
            try:
                file.commit()
            except OSError as err:
                raise ViewerError(file.target, f"cannot write ({err.strerror or err})") from err

    def abort(self) -> None:
        """Drop a recording that failed half way: no ``.rrd`` is left behind."""
        self.rec.disconnect()
        self._stop_server()
        if self._file is not None:
            self._file.discard()
            self._file = None

    def __enter__(self) -> Output:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def wait_for_interrupt() -> None:
    """Block until Ctrl-C (the web viewer and its data server live as long as this process)."""
    with contextlib.suppress(KeyboardInterrupt):
        threading.Event().wait()
