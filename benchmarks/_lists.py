"""Comma-separated benchmark arguments, with the standard library alone: the highway
benchmark's parser also runs in highway-env's venv, without jax or this project."""

from __future__ import annotations


def split_names(text: str) -> list[str]:
    """The names of a comma-separated argument, stripped, empty ones dropped."""
    return [item.strip() for item in text.split(",") if item.strip()]


def counts(text: str, minimum: int = 1) -> list[int]:
    """The integers ≥ `minimum` of a comma-separated argument (seed counts, batch sizes);
    ValueError with the first item that is not one (the whole text when there is none)."""
    items = split_names(text)
    bad = [x for x in items if not x.isdigit() or int(x) < minimum] or ([] if items else [text])
    if bad:
        raise ValueError(bad[0])
    return [int(x) for x in items]
