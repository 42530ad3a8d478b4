"""A page opened in headless Chromium, watched through the DevTools protocol.

`open_page(path)` starts Debian's `chromium` on a free port of 127.0.0.1, loads the file
and returns what a person's browser would have shown wrong: console errors, uncaught
exceptions, failed loads and images that did not decode, with a screenshot; it can
then press keys and evaluate a probe after each (a page's script at work). The
protocol's websocket is spoken with the standard library (RFC 6455, text frames): no
client package is needed.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

TIMEOUT_S = 60.0


def chromium_executable() -> str | None:
    """Debian's `chromium` (or `chromium-browser`) on the PATH, else None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


class WebSocket:
    """A minimal websocket client: connect, send and receive text messages."""

    def __init__(self, url: str, timeout_s: float = TIMEOUT_S) -> None:
        parsed = urlparse(url)
        host, port = parsed.hostname or "127.0.0.1", parsed.port or 80
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET {parsed.path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        self.sock.sendall(request.encode())
        response = b""
        while b"\r\n\r\n" not in response:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("the DevTools websocket closed during the handshake")
            response += chunk
        header, _, self._buffer = response.partition(b"\r\n\r\n")
        if b" 101 " not in header.split(b"\r\n")[0]:
            raise ConnectionError(f"websocket handshake refused: {header[:200]!r}")

    def _read(self, n: int) -> bytes:
        while len(self._buffer) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise ConnectionError("the DevTools websocket closed")
            self._buffer += chunk
        data, self._buffer = self._buffer[:n], self._buffer[n:]
        return data

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        n = len(payload)
        if n < 126:
            header = struct.pack("!BB", 0x80 | opcode, 0x80 | n)
        elif n < 1 << 16:
            header = struct.pack("!BBH", 0x80 | opcode, 0x80 | 126, n)
        else:
            header = struct.pack("!BBQ", 0x80 | opcode, 0x80 | 127, n)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(header + mask + masked)

    def send(self, text: str) -> None:
        self._send_frame(0x1, text.encode())

    def receive(self) -> str:
        """The next text message (fragments joined; pings answered)."""
        message = b""
        while True:
            first, second = self._read(2)
            opcode, length = first & 0x0F, second & 0x7F
            if length == 126:
                (length,) = struct.unpack("!H", self._read(2))
            elif length == 127:
                (length,) = struct.unpack("!Q", self._read(8))
            mask = self._read(4) if second & 0x80 else b""
            payload = self._read(length)
            if mask:
                payload = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
            if opcode == 0x8:
                raise ConnectionError("the DevTools websocket was closed")
            if opcode == 0x9:
                self._send_frame(0xA, payload)
                continue
            if opcode in (0x0, 0x1, 0x2):
                message += payload
                if first & 0x80:
                    return message.decode()

    def close(self) -> None:
        self.sock.close()


@dataclass
class PageCheck:
    """What loading a page showed."""

    console_errors: list[str] = field(default_factory=list)
    failed_loads: list[str] = field(default_factory=list)
    broken_images: list[str] = field(default_factory=list)
    images: int = 0
    title: str = ""
    screenshot_png: bytes = b""
    probes: list[Any] = field(default_factory=list)
    """With a `probe`: its value after the load, then after each key pressed."""
    key_screenshots: list[bytes] = field(default_factory=list)
    """With `keys`: a screenshot after each key pressed."""

    @property
    def problems(self) -> list[str]:
        return [
            *(f"console: {e}" for e in self.console_errors),
            *(f"load failed: {f}" for f in self.failed_loads),
            *(f"image not shown: {i}" for i in self.broken_images),
        ]


class _Session:
    def __init__(self, socket_: WebSocket) -> None:
        self.ws = socket_
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.receive())
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                result: dict[str, Any] = message.get("result", {})
                return result
            self.events.append(message)

    def wait_for(self, method: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        if any(e.get("method") == method for e in self.events):
            return
        while time.monotonic() < deadline:
            message = json.loads(self.ws.receive())
            self.events.append(message)
            if message.get("method") == method:
                return
        raise TimeoutError(f"no {method} within {timeout_s} s")


_IMAGES_JS = (
    "JSON.stringify({title: document.title, images: Array.from(document.images).map("
    "i => ({src: i.getAttribute('src'), ok: i.complete && i.naturalWidth > 0}))})"
)


def _devtools_port(profile: Path, process: subprocess.Popen[bytes]) -> int:
    deadline = time.monotonic() + TIMEOUT_S
    port_file = profile / "DevToolsActivePort"
    while time.monotonic() < deadline:
        if port_file.is_file():
            lines = port_file.read_text().split()
            if lines:
                return int(lines[0])
        if process.poll() is not None:
            raise RuntimeError(f"chromium exited with status {process.returncode}")
        time.sleep(0.1)
    raise TimeoutError("chromium opened no DevTools port")


def open_page(
    page: Path,
    *,
    width: int = 1280,
    height: int = 900,
    scroll_to: str | None = None,
    keys: Sequence[str] = (),
    probe: str | None = None,
) -> PageCheck:
    """Load the file `page` in headless Chromium (see the module docstring); the screenshot
    is of the window, `width` x `height`, scrolled to the element of id `scroll_to`. Then
    each of `keys` is pressed (`KEYS` or a letter), as a person would; `probe`, a JavaScript
    expression (a promise is awaited), is evaluated after the load and after each key."""
    executable = chromium_executable()
    if executable is None:
        raise FileNotFoundError("chromium is not installed")
    # chromium's helper processes may still write to the profile as it is removed
    with tempfile.TemporaryDirectory(
        prefix="rdc-chromium-", ignore_cleanup_errors=True
    ) as profile_dir:
        profile = Path(profile_dir)
        command = [
            executable, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run",
            "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
            f"--user-data-dir={profile}", f"--window-size={width},{height}",
            "--hide-scrollbars", "about:blank",
        ]  # fmt: skip
        log = open(profile / "chromium.log", "wb")
        process = subprocess.Popen(
            command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        try:
            port = _devtools_port(profile, process)
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                targets = json.loads(r.read())
            target = next(t for t in targets if t.get("type") == "page")
            session = _Session(WebSocket(target["webSocketDebuggerUrl"]))
            try:
                check = _check(session, page, scroll_to)
                _press(session, check, keys, probe)
                return _problems(session, check)
            finally:
                session.ws.close()
        finally:
            _stop(process)
            log.close()


def _stop(process: subprocess.Popen[bytes]) -> None:
    """End chromium and every helper process it started (its own process group)."""
    for sig, wait_s in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, sig)
        try:
            process.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue
        # the group's other members: gone once no process answers a null signal
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            try:
                os.killpg(process.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.05)


def _check(session: _Session, page: Path, scroll_to: str | None) -> PageCheck:
    for domain in ("Page", "Runtime", "Log", "Network"):
        session.call(f"{domain}.enable")
    session.call("Page.navigate", url=page.resolve().as_uri())
    session.wait_for("Page.loadEventFired", TIMEOUT_S)
    found = json.loads(session.call("Runtime.evaluate", expression=_IMAGES_JS)["result"]["value"])
    if scroll_to is not None:
        element = f"document.getElementById({json.dumps(scroll_to)})"
        session.call("Runtime.evaluate", expression=f"{element}.scrollIntoView()")
    shot = session.call("Page.captureScreenshot", format="png")
    return PageCheck(
        images=len(found["images"]),
        title=found["title"],
        broken_images=[i["src"] for i in found["images"] if not i["ok"]],
        screenshot_png=base64.b64decode(shot["data"]),
    )


KEYS = {
    "ArrowRight": ("ArrowRight", 39), "ArrowLeft": ("ArrowLeft", 37), "Home": ("Home", 36),
    "End": ("End", 35), "PageDown": ("PageDown", 34), "PageUp": ("PageUp", 33),
}  # fmt: skip
"""The keys `open_page` presses by name: (DOM code, Windows virtual key code)."""


def _evaluate(session: _Session, expression: str) -> Any:
    result = session.call(
        "Runtime.evaluate", expression=expression, awaitPromise=True, returnByValue=True
    )
    return result["result"].get("value")


def _press(session: _Session, check: PageCheck, keys: Sequence[str], probe: str | None) -> None:
    if probe is not None:
        check.probes.append(_evaluate(session, probe))
    for key in keys:
        code, virtual = KEYS[key] if key in KEYS else (f"Key{key.upper()}", ord(key.upper()))
        text = {"text": key} if len(key) == 1 else {}
        for kind in ("keyDown", "keyUp"):
            session.call(
                "Input.dispatchKeyEvent", type=kind, key=key, code=code,
                windowsVirtualKeyCode=virtual, **(text if kind == "keyDown" else {}),
            )  # fmt: skip
        if probe is not None:
            check.probes.append(_evaluate(session, probe))
        shot = session.call("Page.captureScreenshot", format="png")
        check.key_screenshots.append(base64.b64decode(shot["data"]))


def _problems(session: _Session, check: PageCheck) -> PageCheck:
    """`check` with what the page's events show wrong, from the load to the last key."""
    urls = {
        e["params"]["requestId"]: e["params"]["request"]["url"]
        for e in session.events
        if e.get("method") == "Network.requestWillBeSent"
    }
    for event in session.events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            args = params.get("args", [])
            check.console_errors.append(" ".join(str(a.get("value", a)) for a in args))
        elif method == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            check.console_errors.append(
                str(details.get("exception", {}).get("description", details))
            )
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            check.console_errors.append(f"{entry.get('text')} ({entry.get('url', '')})")
        elif method == "Network.loadingFailed":
            url = urls.get(params.get("requestId"), params.get("requestId"))
            check.failed_loads.append(f"{params.get('errorText')} ({url})")
    return check
