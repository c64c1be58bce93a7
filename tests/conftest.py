"""Fixtures shared by the suite: the study's setup (Table I/II) and its feed-forward, built once."""
from __future__ import annotations

import pytest

from host.study.runs import feedforward_for, load_setup


@pytest.fixture(scope="session")
def setup():
    return load_setup()


@pytest.fixture(scope="session")
def ff(setup):
    return feedforward_for(setup)
