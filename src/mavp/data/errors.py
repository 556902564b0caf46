"""Errors the dataset code raises. A CLI catches `DatasetError` and prints its message."""

from __future__ import annotations


class DatasetError(Exception):
    """A dataset on disk is missing, unreadable or inconsistent; the message names the file."""


class InvalidEpisodeError(DatasetError, ValueError):
    """An episode given to the writer has a wrong shape, dtype, length or a non-finite value."""
