"""Signals to process groups, where 'already gone' is an answer, not an error."""
from __future__ import annotations

import os


def signal_group(pgid: int, sig: int) -> bool:
    """Send `sig` to the process group; False when the group no longer exists (every member has
    exited) or is no longer ours to signal (its last member was reaped and the id reused)."""
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        return False
    return True
