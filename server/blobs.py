"""Validated arrays stored once: a canonical, byte-stable npz encoding and its SHA-256."""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Mapping

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.arrays import ArrayFormatError, EnvArraySpec, decode_npz, validate_trajectory
from server.errors import TooLarge, Unprocessable
from server.models import Blob

# A fixed timestamp makes equal arrays encode to equal bytes, so the hash identifies content.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def canonical_npz(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Encode arrays as a compressed npz whose bytes depend only on the arrays."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(
                member, np.asarray(arrays[key], order="C"), allow_pickle=False
            )
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, member.getvalue())
    return buffer.getvalue()


def check_size(data: bytes, limit: int) -> None:
    """Refuse an upload larger than ``limit`` bytes."""
    if len(data) > limit:
        raise TooLarge(f"file too large: {len(data)} bytes, the limit is {limit}")


def validated_npz(data: bytes, spec: EnvArraySpec) -> tuple[bytes, int]:
    """Decode and validate an uploaded npz; return its canonical bytes and its step count T.

    Raises:
        Unprocessable: the archive is unreadable or does not match the env's spec.
    """
    try:
        arrays = validate_trajectory(decode_npz(data), spec)
    except ArrayFormatError as error:
        raise Unprocessable(f"invalid npz: {error}") from error
    return canonical_npz(arrays), int(arrays["actions"].shape[0])


def digest(data: bytes) -> str:
    """The SHA-256 of ``data`` in hex: a blob's identity."""
    return hashlib.sha256(data).hexdigest()


def store_blob(*, session: Session, data: bytes) -> Blob:
    """The blob holding ``data``, inserted unless identical bytes are already stored."""
    sha256 = digest(data)
    blob = session.scalar(select(Blob).where(Blob.sha256 == sha256))
    if blob is None:
        blob = Blob(sha256=sha256, size=len(data), data=data)
        session.add(blob)
        session.flush()
    return blob
