"""PostgreSQL: the lease and the answer as server-side functions, one round trip each.

On PostgreSQL every statement is a round trip to another process; a lease took up to four and
an answer with ``lease_next`` eight, plus ``BEGIN`` and ``COMMIT``. ``leopard_lease`` and
``leopard_answer`` run the same statements as `server.leases` does on SQLite, inside the
database, so each call is one statement and its own transaction. They are ``VOLATILE``
(the default), so each statement in them takes a fresh snapshot: the room check after locking
a candidate sees every lease committed by the lock's earlier holders, as before.

A refusal raises SQLSTATE ``LP401`` (the token the gate left to the call is no longer valid),
``LP404`` (unknown env) or ``LP409`` (the query has all its answers), which rolls the whole
statement back; the caller words the message. A lease alone commits without waiting for the
disk (``synchronous_commit`` off for that transaction only): see ``leopard_lease``. SQLite is
untouched.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-21 22:30:00.000000
"""

from __future__ import annotations

from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

# One leased query as the API shows it (the columns `server.leases` reads by position).
_LEASE_COLUMNS = """
    q_id integer, q_env text, q_priority double precision,
    a_trajectory integer, a_start integer, a_length integer,
    b_trajectory integer, b_start integer, b_length integer, q_run text"""

_LEASED_ROW = """
    SELECT q.id, e.name::text, q.priority::double precision,
           fa.trajectory_id, fa.start, fa.length, fb.trajectory_id, fb.start, fb.length,
           q.run::text
    FROM queries q
    JOIN envs e ON e.id = q.env_id
    JOIN fragments fa ON fa.id = q.fragment_a_id
    JOIN fragments fb ON fb.id = q.fragment_b_id
    WHERE q.id = v_id"""

_NO_LEASE = (
    "NULL::integer, NULL::text, NULL::double precision, "
    + ", ".join(["NULL::integer"] * 6)
    + ", NULL::text"
)

# Open, not answered by me, room once others' live leases count; {env} is the env filter.
# "Not answered by me" names only the query in the subquery's condition: PostgreSQL would
# turn NOT EXISTS into an anti-join, or probe by labeller, reading all of this labeller's
# answers for every lease; this reads the few answers of each candidate looked at.
_CANDIDATE = """
        SELECT q.id INTO v_id FROM queries q
        WHERE q.is_open {env} AND (p_run IS NULL OR q.run = p_run) {skip}
          AND NOT p_me = ANY (
            SELECT a.labeller_id FROM answers a
            WHERE a.query_id = q.id AND a.retracted_at IS NULL)
          AND q.answers_count + (
            SELECT count(*) FROM leases l
            WHERE l.query_id = q.id AND l.expires_at > p_now AND l.labeller_id <> p_me
          ) < q.answers_wanted
        ORDER BY q.priority DESC, q.id
        LIMIT 1 {lock};"""


def _candidate(*, skip: str, lock: str) -> str:
    """Both spellings (with and without the env filter), so each uses its own index."""
    by_env = _CANDIDATE.format(env="AND q.env_id = p_env_id", skip=skip, lock=lock)
    any_env = _CANDIDATE.format(env="", skip=skip, lock=lock)
    return f"""
      IF p_env_id IS NULL THEN{any_env}
      ELSE{by_env}
      END IF;"""


_SKIPPED = "AND NOT (q.id = ANY(v_skip))"

# p_token: the SHA-256 of the caller's token when the gate left its check to this call (a
# token this server process had seen valid), so a revoked or expired one is refused here,
# with nothing done, without a round trip of its own.
_CHECK_TOKEN = """
  IF p_token IS NOT NULL AND NOT EXISTS (
    SELECT 1 FROM tokens t WHERE t.token_hash = p_token AND t.revoked_at IS NULL
      AND (t.expires_at IS NULL OR t.expires_at > p_stamp)
  ) THEN
    RAISE EXCEPTION 'token refused' USING ERRCODE = 'LP401';
  END IF;"""

_TAKE_LEASE = f"""
CREATE OR REPLACE FUNCTION leopard_take_lease(
    p_me integer, p_env_id integer, p_run text, p_now double precision,
    p_expires_at double precision, p_may_wait boolean
) RETURNS TABLE ({_LEASE_COLUMNS}) LANGUAGE plpgsql AS $$
DECLARE
  v_id integer;
  v_skip integer[] := '{{}}';
BEGIN
  -- The lease this labeller already holds: leasing again renews it.
  SELECT q.id INTO v_id FROM leases l JOIN queries q ON q.id = l.query_id
  WHERE l.labeller_id = p_me AND l.expires_at > p_now AND q.is_open
    AND (p_env_id IS NULL OR q.env_id = p_env_id) AND (p_run IS NULL OR q.run = p_run)
  ORDER BY q.priority DESC, q.id LIMIT 1;
  IF FOUND THEN
    UPDATE leases SET expires_at = p_expires_at WHERE query_id = v_id AND labeller_id = p_me;
    RETURN QUERY {_LEASED_ROW};
    RETURN;
  END IF;
  LOOP
    {_candidate(skip=_SKIPPED, lock="FOR UPDATE OF q SKIP LOCKED")}
    IF v_id IS NULL AND p_may_wait AND cardinality(v_skip) = 0 THEN
      -- Every candidate is row-locked by labellers leasing it now; one wanting several
      -- answers may still have room once they commit, so wait for their locks.
      {_candidate(skip="", lock="FOR UPDATE OF q")}
    END IF;
    IF v_id IS NULL THEN
      RETURN;
    END IF;
    -- A new statement, so a new snapshot: it sees the leases of the lock's earlier holders.
    INSERT INTO leases (query_id, labeller_id, expires_at)
    SELECT q.id, p_me, p_expires_at FROM queries q
    WHERE q.id = v_id AND q.is_open AND q.answers_count + (
      SELECT count(*) FROM leases l
      WHERE l.query_id = q.id AND l.expires_at > p_now AND l.labeller_id <> p_me
    ) < q.answers_wanted
    ON CONFLICT (query_id, labeller_id) DO UPDATE SET expires_at = excluded.expires_at;
    IF FOUND THEN
      RETURN QUERY {_LEASED_ROW};
      RETURN;
    END IF;
    v_skip := v_skip || v_id;  -- filled by a lease that committed meanwhile
  END LOOP;
END $$;
"""

_LEASE = f"""
CREATE OR REPLACE FUNCTION leopard_lease(
    p_me integer, p_env text, p_run text, p_now double precision, p_expires_at double precision,
    p_token text, p_stamp timestamp
) RETURNS TABLE ({_LEASE_COLUMNS}) LANGUAGE plpgsql AS $$
DECLARE
  v_env_id integer;
BEGIN{_CHECK_TOKEN}
  -- A lease is disposable (lost in a crash, the query is simply leased again; an answer
  -- needs it, and its own durable commit flushes it too), so it does not wait for the disk.
  PERFORM set_config('synchronous_commit', 'off', TRUE);
  IF p_env IS NOT NULL THEN
    SELECT id INTO v_env_id FROM envs WHERE name = p_env;
    IF NOT FOUND THEN
      RAISE EXCEPTION 'unknown env' USING ERRCODE = 'LP404';
    END IF;
  END IF;
  RETURN QUERY SELECT * FROM leopard_take_lease(p_me, v_env_id, p_run, p_now, p_expires_at, TRUE);
END $$;
"""

# No row: the caller held no live lease on the query (nothing was changed; it says why).
_ANSWER = f"""
CREATE OR REPLACE FUNCTION leopard_answer(
    p_me integer, p_query_id integer, p_choice text, p_seconds double precision,
    p_created_at timestamp, p_now double precision,
    p_next_expires_at double precision, p_next_run text, p_token text
) RETURNS TABLE (answer_id integer, {_LEASE_COLUMNS}) LANGUAGE plpgsql AS $$
DECLARE
  v_env_id integer;
  v_answer_id integer;
  p_stamp timestamp := p_created_at;
BEGIN{_CHECK_TOKEN}
  DELETE FROM leases
  WHERE query_id = p_query_id AND labeller_id = p_me AND expires_at > p_now;
  IF NOT FOUND THEN
    RETURN;
  END IF;
  UPDATE queries SET answers_count = answers_count + 1,
                     is_open = (answers_count + 1 < answers_wanted)
  WHERE id = p_query_id AND is_open RETURNING env_id INTO v_env_id;
  IF NOT FOUND THEN
    RAISE EXCEPTION 'query full' USING ERRCODE = 'LP409';
  END IF;
  INSERT INTO answers (query_id, labeller_id, choice, seconds, created_at)
  VALUES (p_query_id, p_me, p_choice, p_seconds, p_created_at) RETURNING id INTO v_answer_id;
  INSERT INTO feedback_events (env_id, kind, ref_id, choice)
  VALUES (v_env_id, 'preference', v_answer_id, p_choice);
  IF p_next_expires_at IS NULL THEN
    RETURN QUERY SELECT v_answer_id, {_NO_LEASE};
  ELSE
    RETURN QUERY SELECT v_answer_id, n.* FROM (SELECT 1) AS one LEFT JOIN LATERAL
      leopard_take_lease(p_me, v_env_id, p_next_run, p_now, p_next_expires_at, FALSE) AS n
      ON TRUE;
  END IF;
END $$;
"""

_FUNCTIONS = ("leopard_answer", "leopard_lease", "leopard_take_lease")


def upgrade() -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    for statement in (_TAKE_LEASE, _LEASE, _ANSWER):
        op.get_bind().exec_driver_sql(statement)  # as written: no bind-parameter parsing


def downgrade() -> None:
    if op.get_bind().dialect.name != "postgresql":
        return
    for name in _FUNCTIONS:
        op.get_bind().exec_driver_sql(f"DROP FUNCTION IF EXISTS {name}")
