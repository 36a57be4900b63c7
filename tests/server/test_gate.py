"""Memory under hostile uploads: zip bombs and huge bodies are refused before they cost memory.

The server process's resident memory is read from ``/proc`` (its peak, ``VmHWM``, reset just
before the attack), so the test measures the real process, not a model of it.
"""

from __future__ import annotations

import io
import socket
import zipfile
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest

from server.arrays import EnvArraySpec, SpaceSpec
from server.client import LeopardAPIError
from tests.server.helpers import new_env, trajectory
from tests.support.server_process import ServerProcess, table_counts

MB = 1024 * 1024
ALLOWED_GROWTH = 50 * MB  # the bound: within 50 MB of idle
BOMB_BYTES = 600 * MB  # what each bomb asks for once inflated
HUGE_BODY = 600 * MB  # what the unauthenticated client offers to send
# An env whose observations are large frames, so a bomb with the right shapes passes the header
# checks and only the inflated-size cap (LEOPARD_MAX_INFLATED_BYTES, 256 MiB) stops it.
FRAME = [2500, 2500]
FRAME_SPEC = EnvArraySpec(
    observation_space=SpaceSpec(kind="box", shape=FRAME),
    action_space=SpaceSpec(kind="discrete", n=4),
    horizon=50,
)


def _memory(pid: int, field: str) -> int:
    """``VmRSS`` (now) or ``VmHWM`` (peak) of process ``pid``, in bytes."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    raise LookupError(f"{field} missing from /proc/{pid}/status")


def _reset_peak(pid: int) -> None:
    Path(f"/proc/{pid}/clear_refs").write_text("5")  # 5: reset the peak RSS to the current RSS


@pytest.fixture
def idle_memory(leopard_server: ServerProcess) -> Iterator[int]:
    """The server's resident memory before the test (its peak reset to it); after the test,
    checks the peak stayed within `ALLOWED_GROWTH` of it."""
    assert leopard_server.process is not None
    pid = leopard_server.process.pid
    trainer = leopard_server.client("trainer")
    trainer.upload_trajectory(new_env(trainer), trajectory(20))  # warm every upload code path
    idle = _memory(pid, "VmRSS")
    _reset_peak(pid)
    yield idle
    peak = _memory(pid, "VmHWM")
    assert peak - idle <= ALLOWED_GROWTH, f"peak {peak / MB:.0f} MB against idle {idle / MB:.0f} MB"


def _npy_header(shape: tuple[int, ...], descr: str) -> bytes:
    header = io.BytesIO()
    fields = {"descr": descr, "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(header, fields)
    return header.getvalue()


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array)
    return buffer.getvalue()


def _bomb(shape: tuple[int, ...], descr: str, steps: int) -> bytes:
    """An npz whose observations member declares ``shape`` and holds that many zero bytes
    (``BOMB_BYTES`` or so), deflated to well under a megabyte."""
    itemsize = np.dtype(descr).itemsize
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        with archive.open("observations.npy", "w", force_zip64=True) as member:
            member.write(_npy_header(shape, descr))
            chunk, left = bytes(MB), int(np.prod(shape)) * itemsize
            while left > 0:
                member.write(chunk[: min(left, MB)])
                left -= MB
        archive.writestr("actions.npy", _npy(np.zeros(steps, np.int64)))
    return buffer.getvalue()


def test_a_zip_bomb_shaped_for_the_env_is_refused_by_the_inflated_size_cap(
    leopard_server: ServerProcess, idle_memory: int
) -> None:
    trainer = leopard_server.client("trainer")
    env = f"test/Frames-{leopard_server.port}-v0"
    trainer.create_env(env, FRAME_SPEC, fragment_length=4)
    steps = BOMB_BYTES // (FRAME[0] * FRAME[1] * 4) - 1  # float32 frames: 600 MB in all
    data = _bomb((steps + 1, *FRAME), "<f4", steps)
    assert len(data) < 1 * MB
    before = table_counts(leopard_server.db_url)
    with pytest.raises(LeopardAPIError) as error:
        trainer.upload_trajectory(env, data)
    assert error.value.status_code == 413
    assert "inflate to" in error.value.detail
    assert table_counts(leopard_server.db_url) == before


def test_a_zip_bomb_with_the_wrong_shape_is_refused_from_its_header(
    leopard_server: ServerProcess, idle_memory: int
) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)  # observations [T+1, 3]: the bomb declares [N, 3] with N >> horizon
    data = _bomb((BOMB_BYTES // 24, 3), "<f8", 20)
    with pytest.raises(LeopardAPIError) as error:
        trainer.upload_trajectory(env, data)
    assert error.value.status_code == 422
    assert "observations" in error.value.detail


def _offer_body(url: str, head: str, total: int) -> tuple[str, int]:
    """Send ``head`` then up to ``total`` body bytes in 1 MB chunks until the server answers
    or closes; return its status line and how many body bytes went out."""
    address = urlsplit(url)
    sent = 0
    with socket.create_connection((address.hostname, address.port), timeout=30) as sock:
        sock.sendall(head.encode())
        chunk = b"%x\r\n%s\r\n" % (MB, bytes(MB)) if "chunked" in head else bytes(MB)
        sock.settimeout(0.5)
        try:
            while sent < total:
                try:
                    sock.sendall(chunk)
                except TimeoutError:
                    break  # the server stopped reading: its answer is waiting
                sent += MB
        except (BrokenPipeError, ConnectionResetError):
            pass  # answered and closed while we were still sending
        sock.settimeout(30)
        reply = b""
        try:
            while b"\r\n" not in reply:
                data = sock.recv(4096)
                if not data:
                    break
                reply += data
        except ConnectionResetError:
            pass
    status = reply.split(b"\r\n", 1)[0].decode()
    assert status.startswith("HTTP/1.1 "), f"the server closed without an answer: {reply!r}"
    return status, sent


def test_an_unauthenticated_chunked_body_is_refused_unread(
    leopard_server: ServerProcess, idle_memory: int
) -> None:
    head = (
        "POST /api/v1/trajectories HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n"
        "Content-Type: multipart/form-data; boundary=b\r\n\r\n"
    )
    status, sent = _offer_body(leopard_server.url, head, HUGE_BODY)
    assert status.split()[1] == "401", status
    assert sent < HUGE_BODY // 4  # refused long before the client got its body out


@pytest.mark.parametrize("role", [None, "trainer"])
def test_a_declared_oversized_body_is_refused_unread_with_or_without_a_token(
    leopard_server: ServerProcess, idle_memory: int, role: str | None
) -> None:
    auth = f"Authorization: Bearer {leopard_server.tokens[role]}\r\n" if role else ""
    head = (
        f"POST /api/v1/trajectories HTTP/1.1\r\nHost: x\r\n{auth}"
        f"Content-Length: {HUGE_BODY}\r\nContent-Type: multipart/form-data; boundary=b\r\n\r\n"
    )
    status, sent = _offer_body(leopard_server.url, head, HUGE_BODY)
    assert status.split()[1] == "413", status
    assert sent < HUGE_BODY // 4
