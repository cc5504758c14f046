"""What the supported Pythons (3.10 and later) spell differently.

``Unpack`` types ``**options`` with a :class:`typing.TypedDict` (PEP 692): :mod:`typing` has it
from Python 3.11; the type checker reads it from ``typing_extensions``. gcomreg uses it in
annotations only, which are never evaluated (``from __future__ import annotations``), so on
Python 3.10 the name needs only to exist.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

__all__ = ["Unpack"]

if TYPE_CHECKING:
    from typing_extensions import Unpack
elif sys.version_info >= (3, 11):
    from typing import Unpack
else:  # pragma: no cover - Python 3.10: a stand-in for annotations that are never evaluated
    Unpack: Any = None
