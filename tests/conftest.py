"""Shared fixtures: the default pattern database and solver are built once per session."""

import os

import pytest

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def solver():
    from citlalli.startracker.identify.database import DatabaseConfig, load_database
    from citlalli.startracker.solver import Solver

    return Solver(load_database(DatabaseConfig()))
