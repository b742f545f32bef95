"""Incremental messages: a sender transmits only the blocks of its message that changed since it
last reached that receiver; the receiver keeps each neighbour's last copy and patches it.

The receiver rebuilds the full message exactly, whatever the memory or the aggregator, so an
agent's behaviour is the one it has with full messages; only the bytes on the links differ. A
message is cut into ``blocks`` blocks of ``block_bits`` bits (a grid memory: one block a grid
cell, its ``h`` values; the Oracle: one block a byte of its bit-packed map). What a link carries
at a step is a bitmap of the blocks it patches (``ceil(blocks / 8)`` bytes) and those blocks.
Before a first contact the receiver's copy is the message every robot starts with (the memory
of an empty map, or an empty map): it is part of the shared model, never sent.

:class:`DeltaLinks` counts the bytes, batched over episodes and links; :func:`delta_reference`
is the plain per-link version (a receiver's copy per link, patched block by block) that the tests
hold it to. The batched count sends every block changed since the last contact, which is the
plain version's (the blocks where the receiver's copy differs) whenever values only grow, as
under the max aggregator; otherwise it may send a block that changed and changed back.
"""

from __future__ import annotations

import numpy as np

from d2m2n.configs import check_choice, flag
from d2m2n.configs.evaluate import MESSAGES


def check_messages(messages: str) -> str:
    """``messages`` if it names a kind of message, else a one-line :class:`D2M2NError`."""
    check_choice(messages, MESSAGES, flag("messages"))
    return messages


def header_bytes(blocks: int) -> int:
    """Bytes of the bitmap naming the blocks a message patches."""
    return -(-blocks // 8)


def link_bytes(changed: np.ndarray, blocks: int, block_bits: int) -> np.ndarray:
    """Bytes a link carries when it patches ``changed`` blocks (any shape)."""
    return header_bytes(blocks) + -(-(changed.astype(np.int64) * block_bits) // 8)


class DeltaLinks:
    """Byte counts of incremental messages for ``n`` episodes of ``robots`` robots.

    Call :meth:`step` once a step with every robot's message (what it sends now) as
    ``(B, R, blocks, L)`` values of any dtype (codes or floats; equality decides a change).
    """

    def __init__(self, n: int, robots: int, initial: np.ndarray, block_bits: int) -> None:
        initial = np.asarray(initial)  # (blocks, L): the message before anything is seen
        self.blocks, self.block_bits = initial.shape[0], block_bits
        self.last = np.broadcast_to(initial, (n, robots, *initial.shape)).copy()
        self.changed_at = np.full((n, robots, self.blocks), -1, np.int64)
        self.sent_at = np.full((n, robots, robots), -1, np.int64)  # [b, i, j]: i last reached j
        self.total_bytes = 0
        self.messages = 0
        self.max_bytes = 0

    def step(self, t: int, episodes: np.ndarray, msg: np.ndarray, hears: np.ndarray) -> None:
        """Messages ``msg`` ``(B, R, blocks, L)`` sent at step ``t`` (increasing) in
        ``episodes``; ``hears[b, j, i]``: ``j`` hears ``i`` (the simulator's neighbours)."""
        e = episodes
        changed = (msg != self.last[e]).any(-1)  # (B, R, blocks)
        self.changed_at[e] = np.where(changed, t, self.changed_at[e])
        self.last[e] = msg
        link = np.swapaxes(hears, 1, 2)  # [b, i, j]: i sends to j
        fresh = self.changed_at[e][:, :, None, :] > self.sent_at[e][:, :, :, None]
        sizes = link_bytes(fresh.sum(-1), self.blocks, self.block_bits)[link]
        self.total_bytes += int(sizes.sum())
        self.messages += int(sizes.size)
        if sizes.size:
            self.max_bytes = max(self.max_bytes, int(sizes.max()))
        self.sent_at[e] = np.where(link, t, self.sent_at[e])

    def stats(self) -> dict:
        """Mean and largest bytes a message, and how many messages went over the links."""
        return {
            "message_bytes": self.total_bytes / max(self.messages, 1),
            "message_bytes_max": self.max_bytes,
            "messages_sent": self.messages,
            "bytes_sent": self.total_bytes,
        }


def delta_reference(
    initial: np.ndarray, msgs: np.ndarray, hears: np.ndarray, block_bits: int
) -> tuple[list[int], np.ndarray]:
    """The plain protocol for one episode: ``msgs`` ``(T, R, blocks, L)``, ``hears`` ``(T, R,
    R)``. Each receiver keeps a copy of each neighbour's message, the sender patches the blocks
    where that copy differs from its message. Returns the bytes of every message, in order, and
    the copies the receivers rebuilt at each step ``(T, R, R, blocks, L)`` (``[t, j, i]``: what
    ``j`` holds of ``i``)."""
    steps, robots, blocks = msgs.shape[:3]
    copy = np.broadcast_to(np.asarray(initial), (robots, robots, *msgs.shape[2:])).copy()
    sizes, held = [], np.zeros((steps, *copy.shape), msgs.dtype)
    for t in range(steps):
        for i in range(robots):
            for j in range(robots):
                if i == j or not hears[t, j, i]:
                    continue
                patched = 0
                for k in range(blocks):
                    if not np.array_equal(copy[j, i, k], msgs[t, i, k]):
                        copy[j, i, k] = msgs[t, i, k]
                        patched += 1
                sizes.append(int(link_bytes(np.array(patched), blocks, block_bits)))
        held[t] = copy
    return sizes, held
