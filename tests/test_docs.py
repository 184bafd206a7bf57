"""The documentation: the README as a front page, its example run, and the built site in a real browser.

The browser test (slow) serves the built site on 127.0.0.1 and drives headless Chromium (Debian's
``chromium``) over the DevTools protocol: every page loads without a console error or a failed
request, the search finds ``classify_one``, every public name has an entry in the API reference,
and the tutorial's basin figure is on screen (a screenshot, checked for the figure's colours and
kept for a person to look at). It takes the site from ``BASIN_ATLAS_DOCS_SITE`` (``.ci/run``
builds it first) or builds it itself with the docs extra.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import http.server
import importlib
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
import time
import types
import urllib.request
from pathlib import Path

import pytest

from conftest import REPOSITORY

README = REPOSITORY / "README.md"
#: The packages whose __all__ the API reference documents (docs/_ext/basin_atlas_docs.py).
PUBLIC_PACKAGES = ("basin_atlas", "basin_atlas.atlas", "basin_atlas.pipeline", "basin_atlas.publication",
                   "basin_atlas.kernels", "basin_atlas.workflows")


def _code_blocks(text: str, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)


def test_the_readme_is_a_front_page():
    text = README.read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines; the details belong in docs/"
    assert not re.search(r"\bissues?\b", text, flags=re.IGNORECASE), "the README names an issue"
    first, second = _code_blocks(text, "bash")[:2]
    assert first.startswith("python3 -m venv .venv && .venv/bin/pip install -q -e \".[build,plots]\" && "
                            ".venv/bin/basin-atlas build reference --store reference.zarr")
    # CI runs the README's test command verbatim, first.
    ci = (REPOSITORY / ".ci" / "run").read_text(encoding="utf-8")
    assert second.strip() + " \\\n" in ci, ".ci/run must run the README's test command verbatim"
    # Every local link of the README points at a file of the checkout.
    for target in re.findall(r"\]\(((?!https?:)[^)#]+)(?:#[^)]*)?\)", text):
        assert (REPOSITORY / target).exists(), f"README.md links to {target}, which does not exist"


@pytest.mark.slow
def test_the_readme_example_runs(tmp_path):
    """The README's Python example, as a user would paste it: builds the reference atlas, queries, plans."""
    example, = _code_blocks(README.read_text(encoding="utf-8"), "python")
    done = subprocess.run([sys.executable, "-c", example], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    success, time_to_pattern, verified = done.stdout.strip().split(" ", 2)
    assert success in ("True", "False")
    assert success == "False" or float(time_to_pattern) > 0
    assert verified.startswith("[") and verified.count("'") == 8, verified
    assert (tmp_path / "reference.zarr" / "zarr.json").exists()


def _command_lines():
    """Every ``basin-atlas ...`` line in a code block of the README and the docs' pages: (file, line)."""
    pages = [README, *sorted((REPOSITORY / "docs").rglob("*.md"))]
    for page in pages:
        if "_build" in page.parts or "jupyter_execute" in page.parts:
            continue
        for block in re.findall(r"^```[a-z]*\n(.*?)^```", page.read_text(encoding="utf-8"), flags=re.MULTILINE | re.DOTALL):
            for line in block.splitlines():
                for command in re.split(r"\s&&\s", line):
                    command = command.strip().removeprefix("$ ").strip()
                    if re.match(r"(\S*/)?basin-atlas \S", command):
                        yield page.relative_to(REPOSITORY), command


def test_every_command_line_in_the_docs_parses():
    """The commands the README and the docs show exist, with the options they show (click's own parser).

    A synopsis line (``[--workers N]``, ``auto|dask``) is read with its optional parts in and the first
    alternative of each ``a|b``; nothing is run.
    """
    import click

    from basin_atlas.workflows import cli

    checked = 0
    for page, line in _command_lines():
        words = shlex.split(re.sub(r"\s+#.*$", "", line))      # without a trailing comment
        words = [word.strip("[]").split("|")[0] for word in words]
        name, args = words[1], [word for word in words[2:] if word not in ("", "...")]
        assert name in cli.COMMANDS, f"{page}: {line!r}: no command {name!r}"
        command = cli.main.get_command(None, name)
        parser = command.make_parser(click.Context(command, info_name=name))
        try:
            parser.parse_args(args)
        except click.UsageError as error:
            pytest.fail(f"{page}: {line!r}: {error.format_message()}")
        checked += 1
    assert checked >= 20, f"only {checked} command lines found in the docs"


# --- the built site in a browser ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    given = os.environ.get("BASIN_ATLAS_DOCS_SITE")
    if given:
        path = Path(given).resolve()
        assert (path / "index.html").exists(), f"BASIN_ATLAS_DOCS_SITE={given!r} holds no built site"
        return path
    if importlib.util.find_spec("sphinx") is None or importlib.util.find_spec("myst_nb") is None:
        pytest.skip("the docs extra is not installed (pip install -e '.[docs]'); .ci/run installs it")
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", str(REPOSITORY / "docs"), str(out)],
                          capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-5000:]
    return out


@pytest.fixture(scope="module")
def served(site):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Quiet, directory=str(site)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    thread.join(5)


class Page:
    """One Chromium tab over the DevTools protocol (a websocket), recording console errors."""

    def __init__(self, websocket_url: str):
        # tornado comes with distributed (the build extra): a websocket client without another dependency.
        from tornado.ioloop import IOLoop
        from tornado.websocket import websocket_connect

        self._loop = IOLoop()
        self._connection = self._loop.run_sync(lambda: websocket_connect(websocket_url, max_message_size=64 << 20),
                                               timeout=30)
        self._next_id = 0
        self.errors: list[str] = []
        self._events: list[dict] = []
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable")

    def _read(self, timeout: float) -> dict:
        message = self._loop.run_sync(self._connection.read_message, timeout=timeout)
        assert message is not None, "Chromium closed the DevTools connection"
        event = json.loads(message)
        method = event.get("method")
        params = event.get("params", {})
        if method == "Runtime.exceptionThrown":
            details = params["exceptionDetails"]
            self.errors.append(f"exception: {details.get('exception', {}).get('description') or details.get('text')}")
        elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            self.errors.append("console.error: " + " ".join(str(arg.get("value", arg.get("description")))
                                                           for arg in params.get("args", [])))
        elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
            self.errors.append(f"log: {params['entry'].get('text')} {params['entry'].get('url', '')}")
        elif method == "Network.loadingFailed" and not params.get("canceled"):
            self.errors.append(f"request failed: {params.get('errorText')}")
        elif method == "Network.responseReceived" and params["response"]["status"] >= 400:
            self.errors.append(f"HTTP {params['response']['status']}: {params['response']['url']}")
        return event

    def call(self, method: str, timeout: float = 30.0, **params) -> dict:
        self._next_id += 1
        ident = self._next_id
        self._connection.write_message(json.dumps({"id": ident, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        while True:
            event = self._read(max(deadline - time.monotonic(), 0.01))
            if event.get("id") == ident:
                assert "error" not in event, f"{method}: {event['error']}"
                return event.get("result", {})
            self._events.append(event)

    def wait_for(self, method: str, timeout: float = 30.0) -> dict:
        for index, event in enumerate(self._events):
            if event.get("method") == method:
                return self._events.pop(index)
        deadline = time.monotonic() + timeout
        while True:
            event = self._read(max(deadline - time.monotonic(), 0.01))
            if event.get("method") == method:
                return event

    def open(self, url: str) -> None:
        self._events.clear()
        self.call("Page.navigate", url=url)
        self.wait_for("Page.loadEventFired")
        self.settle(0.3)

    def settle(self, seconds: float) -> None:
        """Take events for ``seconds`` (late console errors, scripts run after load)."""
        deadline = time.monotonic() + seconds
        with contextlib.suppress(TimeoutError):
            while time.monotonic() < deadline:
                self._events.append(self._read(max(deadline - time.monotonic(), 0.01)))

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        assert "exceptionDetails" not in result, result["exceptionDetails"]
        return result["result"].get("value")

    def close(self) -> None:
        self._connection.close()
        self._loop.close()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    executable = shutil.which("chromium") or shutil.which("chromium-browser")
    if executable is None:
        pytest.skip("no chromium on PATH (Debian: apt-get install chromium); .ci/run installs it")
    profile = tmp_path_factory.mktemp("chromium")
    process = subprocess.Popen([executable, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
                                "--disable-extensions", "--disable-background-networking", "--hide-scrollbars",
                                "--window-size=1400,1000", "--remote-debugging-address=127.0.0.1",
                                "--remote-debugging-port=0", f"--user-data-dir={profile}", "about:blank"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (port_file.exists() and port_file.read_text().count("\n") >= 1):
            assert process.poll() is None, f"chromium exited with {process.returncode}"
            assert time.monotonic() < deadline, "chromium did not open its DevTools port within 60 s"
            time.sleep(0.1)
        port = int(port_file.read_text().splitlines()[0])
        request = urllib.request.Request(f"http://127.0.0.1:{port}/json/new?about:blank", method="PUT")
        with urllib.request.urlopen(request, timeout=30) as response:
            target = json.load(response)
        page = Page(target["webSocketDebuggerUrl"])
        yield page
        page.close()
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()


def _pages(site: Path) -> list[str]:
    return sorted(str(path.relative_to(site)) for path in site.rglob("*.html")
                  if not path.relative_to(site).parts[0].startswith("_"))


@pytest.mark.slow
def test_every_page_loads_without_console_errors(site, served, browser):
    pages = _pages(site)
    assert len(pages) >= 30, pages
    problems = {}
    for page in pages:
        browser.errors.clear()
        browser.open(f"{served}/{page}")
        if browser.errors:
            problems[page] = list(browser.errors)
    assert not problems, problems


@pytest.mark.slow
def test_the_search_finds_classify_one(served, browser):
    browser.open(f"{served}/search.html?q=classify_one")
    deadline = time.monotonic() + 30
    while True:
        hits = browser.evaluate("Array.from(document.querySelectorAll('#search-results a')).map(a => a.textContent)")
        if hits or time.monotonic() > deadline:
            break
        browser.settle(0.25)
    assert any("classify_one" in hit for hit in hits), hits
    assert not browser.errors, browser.errors


@pytest.mark.slow
def test_every_public_name_is_in_the_api_reference(site):
    for package_name in PUBLIC_PACKAGES:
        package = importlib.import_module(package_name)
        page = (site / "reference" / "api" / f"{package_name.replace('.', '-')}.html").read_text(encoding="utf-8")
        for name in package.__all__:
            is_module = isinstance(getattr(package, name), types.ModuleType)
            entry = f'id="module-{package_name}.{name}"' if is_module else f'id="{package_name}.{name}"'
            also = f"<code class=\"docutils literal notranslate\"><span class=\"pre\">{name}</span></code>: the same"
            assert entry in page or also in page, f"{package_name}.{name} has no entry in the API reference"


@pytest.mark.slow
def test_every_command_and_option_is_in_the_cli_reference(site):
    from basin_atlas.workflows import cli

    page = (site / "reference" / "cli.html").read_text(encoding="utf-8")
    for name in cli.COMMANDS:
        assert f'id="basin-atlas-{name}"' in page, f"basin-atlas {name} is not in the CLI reference"
        for parameter in cli.main.get_command(None, name).params:
            # sphinx-click gives each option an anchor: cmdoption-basin-atlas-<command>-<option>.
            for option in parameter.opts:
                anchor = f'id="cmdoption-basin-atlas-{name}-{option.lstrip("-")}"' if option.startswith("-") else \
                    f'id="cmdoption-basin-atlas-{name}-arg-{parameter.human_readable_name.strip("[].")}"'
                assert anchor in page, f"basin-atlas {name} {option} is not in the CLI reference"


@pytest.mark.slow
def test_the_tutorial_shows_the_basin_figure(served, browser, tmp_path):
    """A screenshot of the first tutorial at its basin figure, kept for a person to look at."""
    import numpy as np
    from matplotlib.image import imread

    browser.open(f"{served}/tutorials/reference-atlas.html")
    images = browser.evaluate(
        "Array.from(document.querySelectorAll('.cell_output img')).map(i => [i.naturalWidth, i.naturalHeight])")
    assert images and all(width > 300 and height > 100 for width, height in images), images
    browser.evaluate("document.querySelector('.cell_output img').scrollIntoView({block: 'center'})")
    browser.settle(0.5)
    png = base64.b64decode(browser.call("Page.captureScreenshot", format="png")["data"])
    target = Path(os.environ.get("BASIN_ATLAS_DOCS_SCREENSHOT", tmp_path / "tutorial-basins.png"))
    target.write_bytes(png)
    print(f"screenshot of the tutorial's basin figure: {target}")
    pixels = (imread(io.BytesIO(png))[..., :3] * 255).round()
    # The panels draw each basin in the label colour of "in the basin" (red) on "elsewhere in R" (green).
    red = np.all(np.abs(pixels - (214, 39, 40)) < 30, axis=-1).sum()
    green = np.all(np.abs(pixels - (152, 223, 138)) < 30, axis=-1).sum()
    assert red > 2000 and green > 2000, (red, green)
    assert not browser.errors, browser.errors
