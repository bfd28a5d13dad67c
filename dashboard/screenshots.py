"""Save a PNG of every dashboard tab, rendered by headless Chromium.

    python -m dashboard.screenshots --store DIR --out docs/screenshots
"""

from __future__ import annotations

import argparse
import socket
import time
from pathlib import Path

from dashboard.app import TABS, Dashboard
from dashboard.browser import Browser

SHOW_BUTTONS = {"Clusters": "Show samples in 3D", "Replay": "Show in 3D"}
"""Buttons that bring a tab's scene into the 3D view."""
CONNECTED_JS = "document.body && document.body.innerText.includes('Connected')"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_dashboard(browser: Browser, port: int, timeout: float = 60.0) -> None:
    """Load the dashboard and wait until its GUI is connected and the tabs are there."""
    browser.goto(f"http://127.0.0.1:{port}/")
    browser.wait_for(CONNECTED_JS, timeout=timeout)
    browser.wait_for(f"[...document.querySelectorAll('[role=tab]')].some(e => e.innerText.trim() === {TABS[-1]!r})",
                     timeout=timeout)


def select_tab(browser: Browser, name: str, timeout: float = 15.0) -> None:
    """Click a tab until the page shows it selected (a click during a re-layout can miss)."""
    selected = (f"[...document.querySelectorAll('[role=tab]')].some(e => e.innerText.trim() === {name!r}"
                " && e.getAttribute('aria-selected') === 'true')")
    deadline = time.monotonic() + timeout
    while not browser.evaluate(selected):
        if time.monotonic() > deadline:
            raise TimeoutError(f"tab {name!r} did not open within {timeout} s")
        if not browser.click_text(name, "[role=tab]"):
            raise RuntimeError(f"No tab {name!r} on the page.")
        time.sleep(0.3)


def dismiss_toasts(browser: Browser) -> None:
    """Close viser's "Software WebGL rendering detected" notification."""
    browser.evaluate("[...document.querySelectorAll('.mantine-Notification-closeButton, "
                     "button[class*=Notification][class*=close]')].forEach(b => b.click())")


def save_all(store: Path, out: Path, settle_s: float = 2.0) -> list[Path]:
    """Start a dashboard on `store`, screenshot every tab into `out`; returns the PNG paths."""
    paths = []
    with Dashboard(store, port=free_port()) as dash, Browser() as browser:
        open_dashboard(browser, dash.port)
        dismiss_toasts(browser)
        for name in TABS:
            select_tab(browser, name)
            if name in SHOW_BUTTONS:
                browser.click_text(SHOW_BUTTONS[name])
            time.sleep(settle_s)
            paths.append(out / f"{name.lower()}.png")
            browser.screenshot(paths[-1])
    return paths


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", type=Path, required=True, help="store root to show")
    parser.add_argument("--out", type=Path, default=Path("docs/screenshots"), help="PNG folder")
    args = parser.parse_args(argv)
    for path in save_all(args.store, args.out):
        print(path)


if __name__ == "__main__":
    main()
