"""Experiments reproducing the paper's Section IV in the simulation (issue 9).

Each experiment is a function returning a plain JSON-safe dict; ``report`` turns them into
the README's results table and ``figures`` into PNGs; ``cli`` is
``gpdmp-worker experiment paper``.
"""
