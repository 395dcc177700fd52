"""Messages as YAML the way ``ros2 topic echo`` prints them (rosidl_runtime_py is not on PyPI).

Fields appear in declaration order, nested messages as mappings, sequences and arrays
as block lists. With ``truncate_length`` (``ros2 topic echo --truncate-length N``), a
sequence longer than N keeps its first N elements followed by the string ``'...'``, and
a longer string keeps its first N characters followed by ``...``. A ``byte`` field
prints as a one-character escaped string (``level: "\\x01"``), as echo shows it.
"""

from __future__ import annotations

import array
from typing import Any

import numpy as np
import yaml


def message_to_plain(msg: Any, truncate_length: int | None = None) -> Any:
    """A message as nested dicts/lists/scalars, in field order."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: message_to_plain(getattr(msg, name), truncate_length)
                for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple, array.array, np.ndarray)):
        values = [message_to_plain(v, truncate_length) for v in list(msg)]
        if truncate_length is not None and len(values) > truncate_length:
            values = values[:truncate_length] + ["..."]
        return values
    if isinstance(msg, bytes):
        return msg.decode("latin-1")
    if isinstance(msg, np.generic):
        return msg.item()
    if isinstance(msg, str) and truncate_length is not None and len(msg) > truncate_length:
        return msg[:truncate_length] + "..."
    return msg


class _EchoDumper(yaml.SafeDumper):
    """Block style everywhere; control characters double-quoted with escapes."""


def message_to_yaml(msg: Any, truncate_length: int | None = None) -> str:
    """One message as ``ros2 topic echo`` YAML, ending with the ``---`` separator."""
    text = yaml.dump(message_to_plain(msg, truncate_length), Dumper=_EchoDumper, default_flow_style=False,
                     sort_keys=False, allow_unicode=False, width=10**6)
    return text + "---\n"
