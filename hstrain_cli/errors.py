"""Errors meant for people: one line naming the file, the key and what is allowed."""

__all__ = ["HstrainError", "RunError", "ScenarioError"]


class HstrainError(Exception):
    """A user-facing error; the CLI prints its message as one line and exits with code 2."""

    exit_code = 2


class RunError(HstrainError):
    """A run that started and then failed (a full disk): one line saying whether it can be
    resumed; exit code 1."""

    exit_code = 1


class ScenarioError(HstrainError):
    """A scenario or parameter file that cannot be used as written."""
