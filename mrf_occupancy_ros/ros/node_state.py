"""The node's state file (``state_path``): where it may be, loading it at start as
``on_bad_state`` says, and saving it (state.py does the file format and the atomic write).

Paths: ``state_path`` and ``map_save_dir`` never have '..' components, whatever sets them;
``map_save_dir`` set live through the parameter service must also be relative (the
absolute folders are the ones configured at start): params.ParamSpec.check. A relative
path is relative to the node's working directory at start. Only the state file's own directory is written: the
file (by rename), its temporary, and an unusable file kept aside as
``<name>.bad-<UTC time>``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Protocol

from ..core.config import MapperConfig
from ..core.mapper import OnlineMapper
from ..errors import StateError
from ..files.params import OnBadState
from ..files.state import read_state, restore_mapper, save_state

QUIET_THROTTLE = 60.0
"""Seconds between repeated error lines of failing autosaves (each is counted all the same)."""


class Logger(Protocol):
    """What the state file logs through (an rclpy node's logger)."""

    def debug(self, message: str, **options: Any) -> Any: ...

    def info(self, message: str, **options: Any) -> Any: ...

    def warning(self, message: str, **options: Any) -> Any: ...

    def error(self, message: str, **options: Any) -> Any: ...


class StateFile:
    """The state file of one node: loaded once at start, saved when asked.

    ``path`` is made absolute at construction (relative = to the working directory then).
    """

    def __init__(self, path: str | Path, on_bad_state: str, logger: Logger):
        self.path = Path(path).absolute()
        self.on_bad_state = OnBadState.of(on_bad_state)
        self.logger = logger
        self.saves = 0
        self.failures = 0
        self._saved_revision: int | None = None  # the mapper revision the file holds

    def load(self, config: MapperConfig) -> OnlineMapper:
        """The saved map in a mapper of ``config``; an empty mapper if there is no file yet or,
        with start_fresh, if the file is unusable (it is kept aside). Raises StateError
        (one line) if the file is unusable and on_bad_state is refuse, or it cannot be moved."""
        if not os.path.lexists(self.path):
            self.logger.info(f"no state file {self.path} yet: starting an empty map")
            return OnlineMapper(config)
        try:
            state = read_state(self.path)
            mapper = restore_mapper(state, config)
        except StateError as error:
            if self.on_bad_state == OnBadState.REFUSE:
                raise StateError(
                    f"{error} (on_bad_state is refuse: not starting; start_fresh would keep the file "
                    "aside and start an empty map)"
                ) from None
            kept = self._keep_aside(error)
            self.logger.warning(f"{error}: kept it as {kept.name} and started an empty map")
            return OnlineMapper(config)
        if state.filter != config.filter:
            self.logger.info(f"the state was filtered with {state.filter}: filtered map recomputed")
        rows, cols = mapper.shape
        self.logger.info(
            f"continuing the map of {self.path}: {cols} x {rows} cells, "
            f"{int(mapper.observed.sum())} observed, origin {mapper.origin}"
        )
        self._saved_revision = mapper.revision
        return mapper

    def unsaved(self, mapper: OnlineMapper) -> bool:
        """True if the map has cells and changed since it was loaded or last saved."""
        rows, cols = mapper.shape
        return rows * cols > 0 and mapper.revision != self._saved_revision

    def save(self, mapper: OnlineMapper, quiet: bool = False) -> tuple[bool, str]:
        """Write the state file atomically; (success, message). A failure is logged as an
        error, a success as info; ``quiet`` (autosave): debug, and failures throttled."""
        try:
            save_state(self.path, mapper)
        except StateError as error:
            self.failures += 1
            if quiet:
                self.logger.error(str(error), throttle_duration_sec=QUIET_THROTTLE)
            else:
                self.logger.error(str(error))
            return False, str(error)
        self.saves += 1
        self._saved_revision = mapper.revision
        message = f"state saved to {self.path}"
        (self.logger.debug if quiet else self.logger.info)(message)
        return True, message

    def save_if_changed(self, mapper: OnlineMapper, quiet: bool = False) -> None:
        """``save`` unless the file already holds the map (or the map has no cells)."""
        if self.unsaved(mapper):
            self.save(mapper, quiet)

    def values(self) -> dict[str, object]:
        """Diagnostics key/values."""
        return {"state_path": str(self.path), "state_saves": self.saves, "state_save_failures": self.failures}

    def _keep_aside(self, error: StateError) -> Path:
        """Rename the unusable file to ``<name>.bad-<UTC time>[-n]`` in its own directory."""
        stem = f"{self.path.name}.bad-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}"
        target = self.path.with_name(stem)
        number = 1
        while os.path.lexists(target):
            target, number = self.path.with_name(f"{stem}-{number}"), number + 1
        try:
            os.rename(self.path, target)
        except OSError as rename_error:
            reason = rename_error.strerror
            raise StateError(f"{error}; cannot keep it aside as {target.name}: {reason}") from None
        return target
