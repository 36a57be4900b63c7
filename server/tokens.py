"""API tokens: created once, shown once, stored only as a SHA-256 digest."""

from __future__ import annotations

import hashlib
import secrets

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Labeller, Token

ROLES = ("labeller", "trainer", "admin")
# What each role may do, as the set of roles it counts as ("admin" may do everything).
ROLE_GRANTS: dict[str, frozenset[str]] = {
    "labeller": frozenset({"labeller"}),
    "trainer": frozenset({"trainer"}),
    "admin": frozenset({"labeller", "trainer", "admin"}),
}


def hash_token(token: str) -> str:
    """The stored form of a token (tokens are random, so a plain SHA-256 suffices)."""
    return hashlib.sha256(token.encode()).hexdigest()


def create_token(*, session: Session, name: str, role: str) -> str:
    """Create a token for labeller ``name`` (created if new) and return it in clear, once.

    Raises:
        ValueError: unknown role, empty name, or a name already registered with another role.
    """
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; choose one of {', '.join(ROLES)}")
    if not name.strip():
        raise ValueError("a token needs a non-empty --name")
    labeller = session.scalar(select(Labeller).where(Labeller.name == name))
    if labeller is None:
        labeller = Labeller(name=name, role=role)
        session.add(labeller)
        session.flush()
    elif labeller.role != role:
        raise ValueError(f"{name!r} already exists with role {labeller.role}, not {role}")
    token = "lp_" + secrets.token_urlsafe(32)
    session.add(Token(labeller_id=labeller.id, token_hash=hash_token(token)))
    return token
