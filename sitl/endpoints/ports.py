"""Free loopback UDP ports for the SITL's and the real firmware's endpoints."""

from __future__ import annotations

import socket

WELL_KNOWN = frozenset({14540, 14550})  # PX4's defaults: other programs on the machine use them


def free_ports(n: int) -> list[int]:
    """``n`` distinct UDP ports free on 127.0.0.1 now (bound together, then released), never
    PX4's well-known 14540/14550."""
    socks: list[socket.socket] = []
    try:
        while len(socks) < n:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            if s.getsockname()[1] in WELL_KNOWN:
                s.close()
                continue
            socks.append(s)
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()
