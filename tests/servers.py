"""Real servers on 127.0.0.1 (free ports) for reading publications: static HTTP with Range support, and S3 (moto).

Each counts the requests it answers, so a test can show that one slice costs O(1) objects.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Requests:
    """Requests a server answered: ``(method, path)`` -> count, and the ranged GETs among them."""

    counts: Counter = field(default_factory=Counter)
    ranged: int = 0

    def total(self, prefix: str = "") -> int:
        return sum(n for (_, path), n in self.counts.items() if path.startswith(prefix))

    def clear(self) -> None:
        self.counts.clear()
        self.ranged = 0


@contextlib.contextmanager
def static_http_server(root: Path):
    """Serve ``root`` over HTTP on 127.0.0.1 (aiohttp static files: Range, HEAD). Yields (base URL, Requests)."""
    from aiohttp import web

    requests = Requests()

    @web.middleware
    async def count(request, handler):
        requests.counts[(request.method, request.path)] += 1
        requests.ranged += "Range" in request.headers
        return await handler(request)

    app = web.Application(middlewares=[count])
    app.router.add_static("/", str(root), show_index=False)
    loop = asyncio.new_event_loop()
    runner = web.AppRunner(app, access_log=None)
    loop.run_until_complete(runner.setup())
    site = web.TCPSite(runner, "127.0.0.1", 0)
    loop.run_until_complete(site.start())
    port = site._server.sockets[0].getsockname()[1]
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{port}", requests
    finally:
        asyncio.run_coroutine_threadsafe(runner.cleanup(), loop).result(timeout=30)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(timeout=30)
        loop.close()


@contextlib.contextmanager
def s3_server():
    """A moto S3 server on 127.0.0.1. Yields (endpoint URL, Requests); set AWS_* credentials yourself."""
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.ERROR)  # one access-log line per request otherwise
    requests = Requests()
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    inner = server._server.app

    def counting(environ, start_response):
        requests.counts[(environ["REQUEST_METHOD"], environ.get("PATH_INFO", ""))] += 1
        requests.ranged += "HTTP_RANGE" in environ
        return inner(environ, start_response)

    server._server.app = counting
    host, port = server.get_host_and_port()
    try:
        yield f"http://{host}:{port}", requests
    finally:
        server.stop()
