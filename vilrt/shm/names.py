"""The one rule for names that become part of a shared-memory object's name (namespaces, CAN
channels): letters, digits, '_' and '-', never empty (no '/' or '.', which would change the
object it names)."""

from __future__ import annotations


def check_name(kind: str, name: object) -> str:
    """`name` as a string, or ValueError naming `kind` when it breaks the rule."""
    text = str(name)
    if not text or not all(c.isalnum() or c in "_-" for c in text):
        raise ValueError(f"{kind} must be letters, digits, '_' or '-', got {name!r}")
    return text
