"""A UDP relay on 127.0.0.1 that drops a seeded share of the datagrams each way: the lossy radio that the mission
bench and the transfer tests put between a client and a vehicle."""

from __future__ import annotations

import random
import selectors
import socket
import threading
from collections.abc import Callable


class LossyRelay(threading.Thread):
    """Forward UDP datagrams between a client and ``upstream`` on 127.0.0.1, dropping a fraction of them (seeded).

    The client sends to ``("127.0.0.1", relay.port)``; the vehicle sees the relay's other socket as its peer.

    :param upstream_port: the vehicle's UDP port on 127.0.0.1
    :param drop: probability of dropping each datagram, either direction
    :param seed: RNG seed
    :param drop_if: (datagram, "to_vehicle" | "to_client") -> drop it as well
    """

    def __init__(self, upstream_port: int, drop: float = 0.2, seed: int = 1,
                 drop_if: Callable[[bytes, str], bool] | None = None) -> None:
        super().__init__(daemon=True)
        self.rng = random.Random(seed)
        self.drop = drop
        self.drop_if = drop_if
        self.client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_side.bind(("127.0.0.1", 0))
        self.port = self.client_side.getsockname()[1]
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self.upstream = ("127.0.0.1", upstream_port)
        self.client_addr: tuple[str, int] | None = None
        self.stop = threading.Event()
        self.forwarded = 0
        self.dropped = 0

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.client_side, selectors.EVENT_READ)
        sel.register(self.vehicle_side, selectors.EVENT_READ)
        while not self.stop.is_set():
            for key, _ in sel.select(timeout=0.05):
                sock = key.fileobj
                data, addr = sock.recvfrom(65536)
                if sock is self.client_side:
                    self.client_addr = addr
                    out, dest = self.vehicle_side, self.upstream
                else:
                    if self.client_addr is None:
                        continue
                    out, dest = self.client_side, self.client_addr
                direction = "to_vehicle" if sock is self.client_side else "to_client"
                if self.rng.random() < self.drop or (self.drop_if is not None and self.drop_if(data, direction)):
                    self.dropped += 1
                    continue
                self.forwarded += 1
                out.sendto(data, dest)
        sel.close()

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=5)
        self.client_side.close()
        self.vehicle_side.close()
