"""Problems found in a scene file, and the one exception the loader raises."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Problem:
    """One thing wrong (or suspicious) in a scene file."""

    severity: str  # "error" or "warning"
    file: str
    key: str  # key path such as "shapes[2].radius"; "" for the whole file
    message: str
    line: int | None = None

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        key = f" {self.key}:" if self.key else ""
        return f"{where}: {self.severity}:{key} {self.message}"


class SceneError(ValueError):
    """A scene file could not be loaded. ``problems`` lists every error found (warnings too)."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        errors = [p for p in self.problems if p.severity == "error"]
        first = errors[0] if errors else self.problems[0]
        self.file, self.key, self.line, self.message = first.file, first.key, first.line, first.message
        super().__init__("\n".join(str(p) for p in (errors or self.problems)))
