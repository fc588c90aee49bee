"""The one exception type the contract raises for bad input."""
from __future__ import annotations


class ContractError(ValueError):
    """A message, parameter or file violates the cell's interface contract.

    ``field`` names the offending field (dotted path), ``value`` is what was found and
    ``reason`` says what the contract expects, so a node can log it, count it and go on.
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}={value!r}: {reason}")


def not_utf8_reason(error: UnicodeDecodeError) -> str:
    """The refusal's reason for a file that is not UTF-8 text (a bit flip, a binary file)."""
    return f"is not UTF-8 text: {error.reason} at byte {error.start}"
