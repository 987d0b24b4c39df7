"""Bearer tokens for the HTTP API and the live page, and its TLS context.

Every route but ``/`` (the live page itself, which holds no data and asks for a token) needs
``Authorization: Bearer <token>`` with a token from the tokens file; without one the answer is
401.
"""

from __future__ import annotations

import hashlib
import hmac
import ssl
from pathlib import Path

from aiohttp import web

PUBLIC = frozenset({"/"})
"""Paths served without a token: the page shell only."""
MIN_TOKEN = 16


class TokenError(ValueError):
    """A tokens file that cannot be used (a one-line message)."""


def load_tokens(path: Path) -> frozenset[bytes]:
    """The SHA-256 digests of the tokens in a file (one per line, ``#`` comments)."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise TokenError(f"--http-tokens {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise TokenError(f"--http-tokens {path}: not a text file of tokens") from None
    tokens = [t.strip() for t in lines if t.strip() and not t.strip().startswith("#")]
    if not tokens:
        raise TokenError(f"--http-tokens {path}: no token in the file")
    short = [k for k, t in enumerate(tokens, 1) if len(t) < MIN_TOKEN or " " in t]
    if short:
        raise TokenError(
            f"--http-tokens {path}: token {short[0]} is shorter than {MIN_TOKEN} characters "
            "or has a space (make one with: python3 -c 'import secrets; "
            "print(secrets.token_urlsafe(32))')"
        )
    return frozenset(hashlib.sha256(t.encode()).digest() for t in tokens)


def protect(app: web.Application, tokens: frozenset[bytes]) -> None:
    """Add the bearer-token check in front of every route of `app` but :data:`PUBLIC`."""

    @web.middleware
    async def check(request: web.Request, handler):
        if request.path in PUBLIC:
            return await handler(request)
        scheme, _, token = request.headers.get("Authorization", "").partition(" ")
        if scheme.lower() == "bearer" and _known(token.strip(), tokens):
            return await handler(request)
        raise web.HTTPUnauthorized(
            text="a bearer token is needed (Authorization: Bearer <token>)",
            headers={"WWW-Authenticate": 'Bearer realm="cranesense"'},
        )

    app.middlewares.append(check)


def _known(token: str, tokens: frozenset[bytes]) -> bool:
    digest = hashlib.sha256(token.encode()).digest()
    # compare with each in constant time: no early exit tells how much matched
    return any([hmac.compare_digest(digest, t) for t in tokens])


def tls_context(cert: Path, key: Path) -> ssl.SSLContext:
    """A server TLS context (TLS 1.2 or later) from a PEM certificate chain and key."""
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(str(cert), str(key))
    except (OSError, ssl.SSLError) as exc:
        raise TokenError(f"--tls-cert {cert} / --tls-key {key}: {exc}") from None
    return ctx
