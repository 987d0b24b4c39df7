"""OPC UA users: names with salted scrypt password hashes, one per line of a file.

A line is ``NAME:scrypt$N$r$p$SALT$HASH`` (salt and hash in base64). ``cranesense users add``
writes them; the OPC UA server checks passwords against them. No password is ever stored.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import re
from pathlib import Path

SCRYPT_N, SCRYPT_R, SCRYPT_P = 2**14, 8, 1
"""scrypt cost: about 16 MiB and tens of ms per check, which makes guessing dear."""
SALT_BYTES = 16
NAME = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")


class UsersError(ValueError):
    """A users file or a user name that cannot be used (a one-line message)."""


def hash_password(password: str, salt: bytes | None = None) -> str:
    """The stored form of `password`: ``scrypt$N$r$p$SALT$HASH`` with a fresh random salt."""
    salt = os.urandom(SALT_BYTES) if salt is None else salt
    digest = _scrypt(password, salt, SCRYPT_N, SCRYPT_R, SCRYPT_P)
    b64 = base64.b64encode
    return f"scrypt${SCRYPT_N}${SCRYPT_R}${SCRYPT_P}${b64(salt).decode()}${b64(digest).decode()}"


def _scrypt(password: str, salt: bytes, n: int, r: int, p: int) -> bytes:
    return hashlib.scrypt(
        password.encode(), salt=salt, n=n, r=r, p=p, maxmem=256 * n * r + (1 << 20), dklen=32
    )


def verify_password(password: str, stored: str) -> bool:
    """Whether `password` matches a stored hash (compared in constant time)."""
    try:
        scheme, n, r, p, salt, digest = stored.split("$")
        if scheme != "scrypt":
            return False
        expected = base64.b64decode(digest, validate=True)
        got = _scrypt(password, base64.b64decode(salt, validate=True), int(n), int(r), int(p))
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(got, expected)


class Users:
    """The users of a users file: ``check(name, password)``."""

    def __init__(self, hashes: dict[str, str]) -> None:
        self.hashes = dict(hashes)
        # an unknown name costs one hash too, so timing does not tell which names exist
        self._dummy = hash_password("", b"\0" * SALT_BYTES)

    @classmethod
    def load(cls, path: Path) -> Users:
        """Read a users file; a malformed line is a :class:`UsersError` naming it."""
        try:
            text = path.read_text()
        except OSError as exc:
            raise UsersError(f"{path}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise UsersError(f"{path}: not a text file of users") from None
        return cls(parse(text, path))

    def check(self, name: str | None, password: str | None) -> bool:
        """Whether `name` is a user and `password` is theirs."""
        stored = self.hashes.get(name or "")
        ok = verify_password(password or "", stored or self._dummy)
        return ok and stored is not None


def parse(text: str, path: Path | str = "users file") -> dict[str, str]:
    """``{name: stored hash}`` from a users file's text."""
    out: dict[str, str] = {}
    for k, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, stored = line.partition(":")
        if not sep or not NAME.match(name) or not stored.startswith("scrypt$"):
            raise UsersError(f"{path} line {k}: expected NAME:scrypt$... (see 'cranesense users')")
        out[name] = stored
    return out


MIN_PASSWORD = 8
"""Fewest characters of a password (NIST SP 800-63B, memorized secrets)."""


def add_user(path: Path, name: str, password: str) -> bool:
    """Add or replace a user in a users file (made owner-only); True if it was new."""
    if not NAME.match(name):
        raise UsersError(f"user name {name!r}: use 1-64 letters, digits or _ . @ -")
    if len(password) < MIN_PASSWORD:
        raise UsersError(
            f"the password has {len(password)} characters: give at least {MIN_PASSWORD}"
        )
    users = Users.load(path).hashes if path.exists() else {}
    new = name not in users
    users[name] = hash_password(password)
    body = "".join(f"{n}:{h}\n" for n, h in users.items())
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(body)
    os.replace(tmp, path)
    return new
