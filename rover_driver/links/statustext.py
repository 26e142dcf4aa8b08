"""Joining MAVLink 2 STATUSTEXT chunks into the vehicle's whole messages.

ArduPilot splits a text longer than the 50-byte ``text`` field into chunks that share a
non-zero ``id``, numbered by ``chunk_seq`` from 0; the last chunk is the one shorter than
50 bytes (a text of exactly 50·n bytes ends with an empty chunk). ``id`` 0 is a message in
one chunk. A message whose last chunk never comes is given out, as far as it got, as soon
as a message with another id arrives, so nothing is held for long. Pure: no pymavlink; the
link feeds it the decoded fields.
"""

from __future__ import annotations

__all__ = ["CHUNK_BYTES", "StatustextJoiner"]

#: the STATUSTEXT ``text`` field's size
CHUNK_BYTES = 50


class StatustextJoiner:
    def __init__(self) -> None:
        self._id = 0
        self._chunks: dict[int, str] = {}

    def feed(self, text: str, message_id: int, chunk_seq: int) -> list[str]:
        """The whole messages this chunk completes (none, one, or an unfinished one
        before it), oldest first."""
        text = text.split("\x00", 1)[0]
        done = []
        if self._chunks and message_id != self._id:
            done.append(self._joined())
        if message_id == 0:
            return [*done, text]
        self._id = message_id
        self._chunks[chunk_seq] = text
        if len(text.encode()) < CHUNK_BYTES:
            done.append(self._joined())
        return done

    def _joined(self) -> str:
        text = "".join(self._chunks[k] for k in sorted(self._chunks))
        self._chunks.clear()
        return text
