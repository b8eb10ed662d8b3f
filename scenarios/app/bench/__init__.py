"""Benchmarks: print figures, never assert them (``citlalli bench``, ``benchmarks/``).

Each benchmark returns a small dataclass or dictionary and has a ``print_*`` companion, so the
figures in the docs come from the same code a user runs. One module per benchmark:

* :mod:`.dynamics` (``bench dynamics``), :mod:`.render` (``bench render``),
  :mod:`.lis` (``bench lis``), :mod:`.identification` (``bench id``), :mod:`.run`
  (``bench run``, with :mod:`.basilisk` for ``--vs-basilisk``), :mod:`.montecarlo`
  (``bench mc``), :mod:`.plugins` (``bench plugins``), :mod:`.camera` (``bench camera``);
* the peers' adapters: :mod:`.tetra3rs_peer`, :mod:`.cedar_peer`, and the programs their
  child interpreters run, :mod:`.basilisk_child` (``python -m``) and :mod:`.cedar_child` (by
  its path, in cedar-solve's own environment);
* what they share: :mod:`.common` (timing summary, a solver's row), :mod:`.fov` (the
  field-of-view conditions).

This package imports none of them (a child interpreter that runs one imports only it).
"""
