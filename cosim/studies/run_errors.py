"""One line of text for a failed study run (what the report and the sweep tables show)."""

from __future__ import annotations

__all__ = ["failure_text"]


def failure_text(exc: BaseException) -> str:
    """``"<ExceptionType>: <message on one line>"``, plus `` -- <last FMU log line>`` if any."""
    text = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    log = getattr(exc, "log", None)
    if log:
        text += f" -- {str(log[-1]).strip()}"
    return f"{type(exc).__name__}: {text or repr(exc)}"
