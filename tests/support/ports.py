"""A free TCP port on 127.0.0.1 (a scheduler's, or an address where nothing listens)."""
from __future__ import annotations

import socket


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
