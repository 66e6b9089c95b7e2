"""The view's listener on foxglove-sdk's server: which clients are connected and what they subscribe to, and a
request to the worker for a topic's latest message when a client subscribes to it."""

from __future__ import annotations

import contextlib
import queue
from typing import Any

from foxglove.websocket import Client, ServerListener


class Listener(ServerListener):
    """Counts clients; asks the worker to send a topic's latest message to a client that subscribes to it."""

    def __init__(self, inbox: queue.Queue[Any]) -> None:
        self.inbox = inbox
        self.clients: set[int] = set()
        self.subscriptions: dict[int, set[int]] = {}

    def on_subscribe(self, client: Client, channel: Any) -> None:
        self.clients.add(client.id)
        self.subscriptions.setdefault(client.id, set()).add(channel.id)
        with contextlib.suppress(queue.Full):  # a stalled view: the topic's next message will come anyway
            self.inbox.put_nowait(("relog", channel.topic))

    def on_unsubscribe(self, client: Client, channel: Any) -> None:
        subs = self.subscriptions.get(client.id)
        if subs is not None:
            subs.discard(channel.id)
            if not subs:
                self.subscriptions.pop(client.id, None)
                self.clients.discard(client.id)
