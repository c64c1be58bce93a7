"""The wire's errors: a frame or a value that the wire cannot carry (WireError), a value outside its
DBC range (WireRangeError), a cyclic frame whose E2E CRC does not match (E2EError), a frame the
host cannot authenticate (AuthError: no key, a session not yet known, a broadcast NMT)."""
from __future__ import annotations


class WireError(ValueError):
    """A frame or a value that the wire cannot carry."""


class WireRangeError(WireError):
    """A value outside its signal's range in the DBC (it would clip or wrap)."""


class E2EError(WireError):
    """A cyclic frame whose CRC does not match its content and CAN id."""


class AuthError(WireError):
    """A frame this host cannot authenticate, or a keyring it cannot use (host/canbus/auth.py)."""
