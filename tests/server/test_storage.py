"""Storage details: canonical npz bytes, hot-path transactions, background WAL checkpoints."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import text
from sqlalchemy.engine import make_url

from server.arrays import decode_npz, encode_npz, validate_trajectory
from server.blobs import canonical_npz, digest, validated_npz
from server.checkpoint import WalCheckpointer
from server.db import Database
from server.errors import Unprocessable
from server.hotpath import SQL, HotConnection
from tests.server.helpers import SPEC, trajectory
from tests.support.server_process import temporary_database


def test_equal_arrays_encode_to_equal_bytes_and_decode_back() -> None:
    arrays = validate_trajectory(trajectory(7, seed=3), SPEC)
    first, second = canonical_npz(arrays), canonical_npz(dict(reversed(list(arrays.items()))))
    assert first == second and digest(first) == digest(second)
    back = decode_npz(first)
    assert sorted(back) == sorted(arrays)
    for key, value in arrays.items():
        np.testing.assert_array_equal(back[key], value)
        assert back[key].dtype == value.dtype


def test_validated_npz_returns_canonical_dtypes_and_length() -> None:
    arrays = trajectory(9) | {"actions": np.arange(9, dtype=np.int32) % 4}
    canonical, length = validated_npz(encode_npz(arrays), SPEC)
    assert length == 9
    assert decode_npz(canonical)["actions"].dtype == np.int64
    with pytest.raises(Unprocessable, match="invalid npz"):
        validated_npz(b"garbage", SPEC)


def test_hot_transaction_rolls_back_everything_on_error(tmp_path: Path) -> None:
    with temporary_database(tmp_path) as url:
        database = Database(url)
        hot = HotConnection(database.engine)
        insert = SQL("INSERT INTO labellers (name, role, created_at) VALUES (:n, 'labeller', :t)")
        with pytest.raises(RuntimeError), hot.transaction() as cursor:
            cursor.run(insert, {"n": "rolled-back", "t": "2026-01-01 00:00:00.000000"})
            raise RuntimeError("fail after the insert")
        with hot.transaction() as cursor:
            cursor.run(insert, {"n": "kept", "t": "2026-01-01 00:00:00.000000"})
        hot.close()
        with database.engine.connect() as connection:
            names = connection.execute(text("SELECT name FROM labellers")).scalars().all()
        database.dispose()
        assert names == ["kept"]


def test_checkpointer_moves_wal_frames_into_the_database(tmp_path: Path) -> None:
    with temporary_database(tmp_path) as url:
        path = Path(make_url(url).database or "")
        database = Database(url, autocheckpoint=False)
        with database.writer() as session:
            for index in range(2000):
                session.execute(
                    text("INSERT INTO labellers (name, role, created_at) VALUES (:n, 'admin', :t)"),
                    {"n": f"person-{index:05d}-" + "x" * 100, "t": "2026-01-01 00:00:00.000000"},
                )
            session.commit()
        # The pool keeps the writer's connection open, so SQLite's close-time checkpoint has
        # not run: the new rows live only in the WAL and the database file has not grown.
        size_before = path.stat().st_size
        checkpointer = WalCheckpointer(url, interval=0.05)
        checkpointer.start()
        deadline = time.monotonic() + 10
        while path.stat().st_size == size_before and time.monotonic() < deadline:
            time.sleep(0.05)
        checkpointer.stop()
        size_after = path.stat().st_size
        database.dispose()
        assert size_after > size_before + 100 * 2000
