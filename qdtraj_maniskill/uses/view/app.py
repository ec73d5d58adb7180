"""See a run's archive in the browser: qdtraj view RUN_DIR (or a suite folder), then open the URL it prints.

The page shows the object as the task loads it (its moving part in red, posed at s_init), the
floor, the robot, and one dot per elite at its start position: successful trajectories coloured
by fitness, grasps without success in pink, starts without a grasp (hidden by default) in grey.
The panel filters the dots by fitness, picks an elite (a list of the best and of the most spread
ones, or a click next to a dot) and plays its trajectory at the 20 Hz control rate (play, step,
speed): the robot follows the recorded TCP path (the whole arm where the archive holds its joint
path) and the moving part the recorded joint path. It also lists the families of successful
grasps (successful starts grouped by the link they grasp and by region) and draws a box around
each. A suite folder (qdtraj suite) opens on the list of its tasks; each opens that run's page.

The server listens on 127.0.0.1 (--host, --port) until Ctrl-C. A folder that is neither a run nor
a suite, a run whose object files moved (--partnet-dir names where they are now) or a port in
use (the message names the next free one) is reported in one line, with exit status 2, before
the server starts.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import socket
import threading
from collections.abc import Callable
from pathlib import Path

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
PORT_SEARCH = 100
"""Ports after a busy one tried for the suggestion of a free one."""


def port_is_free(host: str, port: int) -> bool:
    """Nothing listens on ``host:port`` (a server can bind it now)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((host, port))
        except OSError as error:
            if error.errno in (errno.EADDRINUSE, errno.EACCES):
                return False
            raise
    return True


def check_port(host: str, port: int) -> None:
    """Raises :class:`ViewInputError` when ``port`` is taken, naming the next free one.

    Raises:
        ViewInputError: the port is out of range, in use, or ``host`` is not an address of this machine.
    """
    from .run_data import ViewInputError

    if not 0 <= port <= 65535:
        raise ViewInputError(f"--port {port}: a port is a number from 0 to 65535")
    try:
        free = port_is_free(host, port)
    except OSError as error:
        raise ViewInputError(f"--host {host}: cannot listen there ({error.strerror or error})") from None
    if free:
        return
    for candidate in range(port + 1, min(port + PORT_SEARCH, 65535) + 1):
        if port_is_free(host, candidate):
            raise ViewInputError(
                f"port {port} on {host} is in use (another qdtraj view or server?); "
                f"the next free port is {candidate}: pass --port {candidate}"
            )
    raise ViewInputError(
        f"port {port} on {host} is in use, and so are the {PORT_SEARCH} after it: pass --port with a free one"
    )


class ViewApp:
    """The server and the page of one run folder or suite folder.

    Args:
        path: a ``qdtraj run`` folder or a ``qdtraj suite`` folder.
        host, port: where to listen (``port`` 0: any free port).
        partnet_dir: where the PartNet-Mobility objects are now, when the run's folder moved.

    Raises:
        ViewInputError: see the module docstring.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        partnet_dir: str | os.PathLike | None = None,
    ) -> None:
        from .run_data import check_run_folder, load_view_run
        from .scene import ViewScene
        from .suite_index import is_suite_folder, suite_tasks

        path = Path(path)
        suite = is_suite_folder(path)
        if suite and not any(task.run_dir is not None for task in suite_tasks(path)):
            from .run_data import ViewInputError

            raise ViewInputError(f"{path}: a suite folder without a finished run: nothing to view")
        if not suite:
            check_run_folder(path)
        check_port(host, port)
        scene = None if suite else ViewScene(load_view_run(path, partnet_dir=partnet_dir))
        try:
            import viser
        except ImportError:
            from .run_data import ViewInputError

            raise ViewInputError("the viewer needs viser: pip install 'qdtraj-maniskill[view]'") from None

        from .server import RunPage
        from .suite_index import SuitePage

        with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: the command prints its own line
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if port and self.server.get_port() != port:
            # Taken between the check and the start: viser moved on to the next port.
            taken = self.server.get_port()
            self.server.stop()
            from .run_data import ViewInputError

            raise ViewInputError(
                f"port {port} on {host} was taken while the page was built; "
                f"the next free port is {taken}: pass --port {taken}"
            )
        self.page = (
            RunPage(self.server, scene) if scene is not None else SuitePage(self.server, path, partnet_dir=partnet_dir)
        )
        self.scene = scene

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = socket.gethostname() if host in ("0.0.0.0", "::") else f"[{host}]" if ":" in host else host
        return f"http://{shown}:{self.server.get_port()}/"

    def stop(self) -> None:
        """Stops the playback and the server."""
        self.page.close()
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()


def serve(
    path: str | os.PathLike,
    *,
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    partnet_dir: str | os.PathLike | None = None,
    announce: Callable[[str], None] = print,
    stop: threading.Event | None = None,
) -> None:
    """Serves the page of ``path`` until Ctrl-C or ``stop`` is set (module docstring).

    Raises:
        ViewInputError: see the module docstring.
    """
    app = ViewApp(path, host=host, port=port, partnet_dir=partnet_dir)
    what = (
        f"{len(app.scene.archive):,} elites of {app.scene.run.config.task}"
        if app.scene is not None
        else f"suite {Path(path).name}"
    )
    announce(f"qdtraj view: {what} at {app.url} (Ctrl-C stops)")
    stop = stop or threading.Event()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
