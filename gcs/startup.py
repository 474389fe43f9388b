"""Opening and closing what a run uses: the tlog, the link (or the replayed log), the --sitl child.

open_session(args) is a context manager yielding a Session; whatever it opened is closed, and a
started simulator is stopped, when the block ends however it ends.
"""

from contextlib import ExitStack, contextmanager
from dataclasses import replace
import logging
import sys
from typing import Callable

from gcs.link import DEFAULT_CONNECT, Link
from gcs.sitl_child import SitlChild, free_udp_port, sitl_command, udp_port_in
from gcs.sources import LiveSource, ReplaySource
from gcs.tlog import TlogWriter

log = logging.getLogger(__name__)


class Session:
    """What a run needs: where messages come from, the screen title, the link's description (URL or
    replayed file) and a hook called every turn (tlog flushing, watching the simulator)."""

    def __init__(self, source, title: str, connect: str, on_turn: Callable, links: list[str] = ()):
        self.source, self.title, self.connect, self.on_turn = source, title, connect, on_turn
        self.links = list(links) or [connect]
        """The URL of each link, in order (the link index of gcs.fleet's keys)."""


def _fail(message: str) -> None:
    """A start-up failure the user can fix: one line, exit status 2."""
    print(f"gcs-monitor: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _sitl_connection(args) -> tuple[str, list[str]]:
    """(URL to connect to, simulator arguments) for --sitl: reuse its --udp port, or pick a free one."""
    sitl_args = list(args.sitl)
    port = udp_port_in(sitl_args)
    if port is None and args.connect is None:
        port = free_udp_port()
        sitl_args = ["--udp", str(port)] + sitl_args
    connect = args.connect[0] if args.connect else f"udpin:127.0.0.1:{port}"
    return connect, sitl_args


def _child_watch(child: SitlChild):
    reported = []

    def on_turn(monitor) -> None:
        code = child.exit_code()
        if code is not None and not reported:
            reported.append(code)
            text = f"sitl-quad exited with status {code}; its output is in {child.log_path}"
            log.warning("%s", text)
            monitor.ui = replace(monitor.ui, notice=text)
    return on_turn


@contextmanager
def open_session(args):
    """Yield the Session for the parsed arguments of gcs.cli."""
    with ExitStack() as stack:
        if args.replay:
            source = ReplaySource(args.replay, speed=None if args.headless else args.replay_speed)
            stack.callback(source.close)
            yield Session(source, f"gcs-monitor · replay {args.replay}", args.replay, lambda monitor: None)
            return
        sitl_args = None
        urls = args.connect or [DEFAULT_CONNECT]
        if args.sitl is not None:
            connect, sitl_args = _sitl_connection(args)
            urls = [connect]
        connect = " ".join(urls)
        tlog = None
        if args.tlog:
            try:
                tlog = TlogWriter(args.tlog)
            except OSError as error:
                _fail(f"--tlog: cannot write {args.tlog}: {error.strerror}")
            stack.callback(tlog.close)
        links = []
        for index, url in enumerate(urls):
            try:
                links.append(Link(url, args.forward, record=tlog.write if tlog else None,
                                  signing_key=args.signing_key, index=index))
            except (OSError, ValueError) as error:
                for link in links:
                    link.close()
                _fail(f"cannot open {url}: {getattr(error, 'strerror', None) or error}")
        source = LiveSource(links)
        stack.callback(source.close)
        title = f"gcs-monitor · {connect}" if len(urls) == 1 else f"gcs-monitor · {len(urls)} links {connect}"
        watchers = [lambda monitor: tlog.flush_if_due()] if tlog else []
        if sitl_args is not None:
            child = SitlChild(sitl_command(args.sitl_command) + sitl_args)
            try:
                child.start()
            except OSError as error:
                _fail(f"--sitl: cannot start {' '.join(child.command)}: {error.strerror or error}")
            stack.callback(child.stop)
            title += f" · sitl-quad pid {child.process.pid} (output {child.log_path})"
            watchers.append(_child_watch(child))

        def on_turn(monitor) -> None:
            for watch in watchers:
                watch(monitor)
        yield Session(source, title, connect, on_turn, urls)
