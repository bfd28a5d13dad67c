"""Small helpers over viser widgets."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

import viser

NONE = "(none)"
"""The option a dropdown shows when there is nothing to choose."""


def set_options(dropdown: viser.GuiDropdownHandle, options: Sequence[str],
                on_same: Callable[[], None]) -> None:
    """Replace a dropdown's options, keeping its value where it is still offered.

    When the value changes, viser calls the dropdown's update callbacks; when it does not,
    `on_same()` is called instead, so the view is refreshed exactly once either way.
    """
    options = list(options) or [NONE]
    current = dropdown.value
    dropdown.options = options
    if dropdown.value == current:
        on_same()


def locked(lock: threading.RLock, fn: Callable[[], None]) -> Callable[[object], None]:
    """A viser callback that runs `fn()` holding the dashboard's lock (callbacks come from
    viser's threads while the poll thread updates the same widgets)."""
    def callback(_event: object) -> None:
        with lock:
            fn()
    return callback
