"""Reading an uploaded npz under the size limit and validating it off the event loop."""

from __future__ import annotations

from fastapi import Request, UploadFile
from starlette.concurrency import run_in_threadpool

from server import crud
from server.blobs import validated_npz
from server.db import Database
from server.errors import TooLarge


def refuse_oversize_body(request: Request, limit: int) -> None:
    """Refuse early when the declared body is far beyond the limit (multipart adds headers)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit + 64 * 1024:
        raise TooLarge(f"file too large: request body of {declared} bytes, the limit is {limit}")


async def read_upload(file: UploadFile, limit: int) -> bytes:
    """The file's bytes. Raises TooLarge (413) when it holds more than ``limit`` bytes."""
    await file.seek(0)
    data = await file.read(limit + 1)
    if len(data) > limit:
        raise TooLarge(f"file too large: more than {limit} bytes, the limit is {limit}")
    return data


async def validated_upload(
    db: Database, env_name: str, file: UploadFile, limit: int
) -> tuple[bytes, int]:
    """Read and validate an upload for ``env_name``; return canonical npz bytes and steps T.

    Raises:
        NotFound: unknown env.  TooLarge: over ``limit``.  Unprocessable: invalid npz.
    """
    with db.reader() as session:
        spec = crud.env_spec(crud.get_env_row(session=session, name=env_name))
    data = await read_upload(file, limit)
    # Decoding and checking arrays is CPU work: keep it off the event loop.
    return await run_in_threadpool(validated_npz, data, spec)
