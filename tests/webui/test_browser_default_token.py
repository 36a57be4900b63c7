"""The UI's default token (``leopard ui --token``, what ``leopard up`` passes) signs in only
browsers on this machine; a browser reaching the page over the network signs in with its own."""

from __future__ import annotations

import fcntl
import ipaddress
import os
import socket
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.processes import stop_process, wait_until_answering
from tests.support.server_process import free_port, running_server, temporary_database

pytestmark = pytest.mark.browser
SIOCGIFADDR = 0x8915


def _network_address() -> str:
    """An IPv4 address of this machine that is not loopback (how another machine reaches it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        for _index, name in socket.if_nameindex():
            try:
                request = struct.pack("256s", name.encode()[:15])
                packed = fcntl.ioctl(probe.fileno(), SIOCGIFADDR, request)
            except OSError:
                continue  # no IPv4 address on this interface
            address = socket.inet_ntoa(packed[20:24])
            if not ipaddress.ip_address(address).is_loopback:
                return address
    raise RuntimeError("this machine has no non-loopback IPv4 address to browse from")


def test_only_a_browser_on_this_machine_gets_the_default_token(tmp_path: Path) -> None:
    from tests.webui.support import chromium, token_field

    with temporary_database(tmp_path) as url, running_server(url) as server:
        default = server.token("labeller", "local-labeller")
        own = server.token("labeller", "remote-labeller")
        port = free_port()
        command = [sys.executable, "-m", "leopard.cli", "ui", "--server", server.url]
        command += ["--host", "0.0.0.0", "--port", str(port), "--token", default]
        command += ["--cache-dir", str(tmp_path / "cache")]
        environment = {**os.environ, "MUJOCO_GL": "egl"}
        environment.pop("LEOPARD_TOKEN", None)
        with open(tmp_path / "ui.log", "ab") as log:
            ui = subprocess.Popen(command, stdout=log, stderr=log, env=environment)
        try:
            wait_until_answering(ui, f"http://127.0.0.1:{port}", name="leopard ui", timeout=60)
            with chromium() as browser:
                local = browser.new_context().new_page()
                local.goto(f"http://127.0.0.1:{port}")
                local.get_by_text("Signed in as local-labeller").wait_for(timeout=60_000)

                remote = browser.new_context().new_page()  # its own, empty localStorage
                remote.goto(f"http://{_network_address()}:{port}")
                remote.get_by_text("Please enter your labeller token").wait_for(timeout=60_000)
                assert not remote.get_by_text("Signed in as").is_visible()
                token_field(remote).fill(own)
                remote.get_by_role("button", name="Sign in").click()
                remote.get_by_text("Signed in as remote-labeller").wait_for(timeout=60_000)

                # Through a reverse proxy on this machine every browser's peer is loopback;
                # the proxy's forwarding header marks it as someone else's.
                proxied = browser.new_context(
                    extra_http_headers={"X-Forwarded-For": "203.0.113.9"}
                ).new_page()
                proxied.goto(f"http://127.0.0.1:{port}")
                proxied.get_by_text("Please enter your labeller token").wait_for(timeout=60_000)
                assert not proxied.get_by_text("Signed in as").is_visible()
        finally:
            stop_process(ui)
