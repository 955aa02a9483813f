"""Flight recorder: every MAVLink message sent and received, as a .tlog.

A .tlog is what MAVProxy and Mission Planner write and what ``mavlogdump.py`` / MAVExplorer read:
per message an 8-byte big-endian microsecond UNIX timestamp then the message's bytes. pymavlink's own
``setup_logfile`` records only received messages; a flight record needs the commands too, so both
directions go through here. The log is written to ``NAME.part`` (flushed every message, so a crash
leaves a readable prefix) and renamed to ``NAME`` when the flight ends.
"""

from __future__ import annotations

import os
import struct
import threading
import time
from pathlib import Path


class TlogRecorder:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.part, "wb")
        except OSError as e:
            raise OSError(f"{self.path}: cannot write the flight log: {e.strerror}") from None
        self._lock = threading.Lock()
        self.count = 0

    def record(self, msg) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        usec = int(time.time() * 1e6) & ~3
        with self._lock:
            if self._f.closed:
                return
            self._f.write(struct.pack(">Q", usec) + msg.get_msgbuf())
            self._f.flush()
            self.count += 1

    def close(self) -> None:
        with self._lock:
            if self._f.closed:
                return
            self._f.close()
            os.replace(self.part, self.path)
