"""Small helpers over viser widgets."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import viser

if TYPE_CHECKING:
    from dashboard.store_view import StoreView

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


class ArtifactPicker:
    """A dropdown of the store's published artifacts that pass `accept(manifest)`, newest first.

    `on_change()` runs (under `lock`) whenever the picked artifact changes, by hand or because
    `refresh()` found a different set of artifacts.
    """

    def __init__(self, gui: viser.GuiApi, label: str, view: StoreView,
                 accept: Callable[[dict], bool], on_change: Callable[[], None],
                 lock: threading.RLock):
        self.view = view
        self.accept = accept
        self.on_change = on_change
        self.choices: dict[str, str] = {}
        self.dropdown = gui.add_dropdown(label, [NONE])
        self.dropdown.on_update(locked(lock, on_change))

    @property
    def key(self) -> str | None:
        return self.choices.get(self.dropdown.value)

    def refresh(self) -> None:
        found = {f"{m.get('label', m.get('stage'))} · {m['key'][:8]}": m["key"]
                 for m in self.view.manifests() if self.accept(m)}
        if found != self.choices:
            self.choices = found
            set_options(self.dropdown, list(found), self.on_change)
