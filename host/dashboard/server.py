"""The dashboard's server: a Bokeh server (tornado) on localhost serving one Page per browser session,
all reading one LiveModel. Run in the caller's thread (`serve_forever`, the CLI) or on a thread of
its own (`start`, tests and a script that goes on)."""
from __future__ import annotations

import asyncio
import socket
import threading

from bokeh.application import Application
from bokeh.application.handlers.function import FunctionHandler
from bokeh.server.server import Server
from tornado.ioloop import IOLoop

from host.dashboard.page import DashboardContext, Page


class DashboardServer:
    """The page at http://127.0.0.1:PORT/ (port 0: a free one, `port` once started)."""

    def __init__(self, ctx: DashboardContext, port: int = 5006, address: str = "127.0.0.1") -> None:
        self.ctx, self.address, self._port = ctx, address, port
        self._server: Server | None = None
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None

    def _make_doc(self, doc) -> None:
        Page(doc, self.ctx)          # kept alive by its document's callbacks, gone with the session

    def _build(self) -> Server:
        app = Application(FunctionHandler(self._make_doc))
        # the page's own origin only (a page elsewhere must not reach a server that commands drives):
        # port 0 is resolved to a free port first, so that the allow-list names it
        if self._port == 0:
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sk:
                sk.bind((self.address, 0))
                self._port = sk.getsockname()[1]
        origins = [f"{h}:{self._port}" for h in sorted({self.address, "localhost", "127.0.0.1"})]
        server = Server({"/": app}, io_loop=IOLoop.current(), port=self._port, address=self.address,
                        allow_websocket_origin=origins, check_unused_sessions_milliseconds=2000,
                        unused_session_lifetime_milliseconds=5000)
        server.start()
        return server

    @property
    def port(self) -> int:
        assert self._server is not None, "not started"
        return self._server.port

    @property
    def url(self) -> str:
        return f"http://{self.address}:{self.port}/"

    def serve_forever(self) -> None:
        """Until the loop is stopped (stop(), or Ctrl-C in the caller)."""
        asyncio.set_event_loop(asyncio.new_event_loop())
        self._server = self._build()
        self._started.set()
        self._server.io_loop.start()

    def start(self, timeout_s: float = 10.0) -> "DashboardServer":
        def run() -> None:
            try:
                self.serve_forever()
            except BaseException as e:      # kept for start() to raise in the caller's thread
                self._error = e
                self._started.set()

        self._thread = threading.Thread(target=run, name="dashboard", daemon=True)
        self._thread.start()
        self._started.wait(timeout_s)
        if self._error is not None:
            raise self._error
        return self

    def stop(self) -> None:
        if self._server is None:
            self.ctx.executor.shutdown(wait=False, cancel_futures=True)
            return
        loop = self._server.io_loop

        def halt() -> None:
            self._server.stop()
            loop.stop()

        loop.add_callback(halt)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.ctx.executor.shutdown(wait=False, cancel_futures=True)
