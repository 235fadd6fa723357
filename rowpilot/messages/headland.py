"""Messages of the headland part (see docs/ARCHITECTURE.md). Owned by that part."""
from __future__ import annotations

import msgspec  # noqa: F401

from rowpilot.messages import Message, register  # noqa: F401
