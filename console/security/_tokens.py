"""Tokens: generated per start, or read from a TOML auth file (``--auth-file``).

The auth file::

    [tokens]
    operator = "a long random string"
    observer = "another one"          # optional

Each token must be at least 16 characters and the two must differ.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ._policy import Role

__all__ = ["TokenStore", "AuthFileError", "load_auth_file", "MIN_TOKEN_LENGTH"]

MIN_TOKEN_LENGTH = 16


class AuthFileError(ValueError):
    """The auth file cannot be used; the message is one line naming what to change."""


@dataclass(frozen=True)
class TokenStore:
    """The operator token and (optionally) the observer token."""

    operator: str
    observer: str | None = None
    source: str = "generated"
    """"generated" (printed once by ``serve``) or the auth file's path."""

    @classmethod
    def generate(cls) -> "TokenStore":
        return cls(operator=secrets.token_urlsafe(24), observer=secrets.token_urlsafe(24))

    def role_of(self, token: str | None) -> Role | None:
        """The role of ``token`` (constant-time compare), or None."""
        if not token:
            return None
        t = token.encode()
        role = None
        if hmac.compare_digest(t, self.operator.encode()):
            role = Role.OPERATOR
        if self.observer is not None and hmac.compare_digest(t, self.observer.encode()):
            role = role or Role.OBSERVER
        return role

    @property
    def cookie_name(self) -> str:
        """One cookie name per set of tokens: two consoles on one host keep their own cookies."""
        h = hashlib.sha256((self.operator + "\0" + (self.observer or "")).encode()).hexdigest()[:10]
        return f"mipexo-{h}"


def load_auth_file(path: str | os.PathLike) -> TokenStore:
    """Read ``[tokens]`` from a TOML file; AuthFileError (one line) when it cannot be used."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise AuthFileError(f"--auth-file {p}: no such file") from None
    except OSError as exc:
        raise AuthFileError(f"--auth-file {p}: cannot read it ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise AuthFileError(f"--auth-file {p}: not valid TOML ({exc})") from None
    tokens = data.get("tokens")
    if not isinstance(tokens, dict):
        raise AuthFileError(f"--auth-file {p}: needs a [tokens] table with operator = \"...\" (and optionally observer = \"...\")")
    unknown = set(tokens) - {"operator", "observer"}
    if unknown:
        raise AuthFileError(f"--auth-file {p}: unknown key(s) in [tokens]: {', '.join(sorted(unknown))} (allowed: operator, observer)")
    op, ob = tokens.get("operator"), tokens.get("observer")
    for name, v in (("operator", op), ("observer", ob)):
        if v is None and name == "observer":
            continue
        if not isinstance(v, str) or len(v) < MIN_TOKEN_LENGTH or v != v.strip():
            raise AuthFileError(f"--auth-file {p}: tokens.{name} must be a string of at least {MIN_TOKEN_LENGTH} characters without surrounding spaces")
    if op == ob:
        raise AuthFileError(f"--auth-file {p}: tokens.operator and tokens.observer must differ")
    try:
        if os.name == "posix" and p.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            import warnings

            warnings.warn(f"--auth-file {p} is readable by other users (chmod 600 {p})", stacklevel=2)
    except OSError:
        pass
    return TokenStore(operator=op, observer=ob, source=str(p))
