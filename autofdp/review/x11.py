"""The review window's X11 side, through Xlib by ctypes: its title, and whether a display is there.

open3d has no call to retitle a window, and without a reachable display it silently falls back
to an invisible offscreen (EGL) context; both are handled here.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys
from collections.abc import Callable

from autofdp.errors import AutofdpError

logger = logging.getLogger(__name__)


class WindowTitle:
    """Set (and read) the title of our X11 window by ctypes Xlib; falls back to the terminal.

    Parameters
    ----------
    initial : str
        The unique title the window was created with (how it is found).
    say : callable
        Where titles go when there is no X11.
    """

    def __init__(self, initial: str, say: Callable[[str], None] = print) -> None:
        self.initial = initial
        self.say = say
        self.window: int | None = None
        self.current = initial
        #: A title :meth:`set` could not give the window yet.
        self.pending: str | None = None
        self._x11 = None
        self._display = None
        name = ctypes.util.find_library("X11")
        if name and os.environ.get("DISPLAY"):
            try:
                self._x11 = ctypes.cdll.LoadLibrary(name)
                self._setup()
            except (OSError, AttributeError) as exc:
                logger.debug("no Xlib for the window title: %s", exc)
                self._x11 = None

    def _setup(self) -> None:
        x11 = self._x11
        x11.XOpenDisplay.restype = ctypes.c_void_p
        x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
        x11.XDefaultRootWindow.restype = ctypes.c_ulong
        x11.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
        x11.XQueryTree.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_ulong),
                                   ctypes.POINTER(ctypes.c_ulong),
                                   ctypes.POINTER(ctypes.POINTER(ctypes.c_ulong)),
                                   ctypes.POINTER(ctypes.c_uint)]
        x11.XFetchName.argtypes = [ctypes.c_void_p, ctypes.c_ulong,
                                   ctypes.POINTER(ctypes.c_char_p)]
        x11.XStoreName.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_char_p]
        x11.XInternAtom.restype = ctypes.c_ulong
        x11.XInternAtom.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int]
        x11.XChangeProperty.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_ulong,
                                        ctypes.c_ulong, ctypes.c_int, ctypes.c_int,
                                        ctypes.c_char_p, ctypes.c_int]
        x11.XFlush.argtypes = [ctypes.c_void_p]
        x11.XFree.argtypes = [ctypes.c_void_p]
        self._display = x11.XOpenDisplay(None)
        if not self._display:
            self._x11 = None

    def _name_of(self, window: int) -> str | None:
        name = ctypes.c_char_p()
        if self._x11.XFetchName(self._display, window, ctypes.byref(name)) and name.value:
            text = name.value.decode("utf-8", "replace")
            return text
        return None

    def _find(self, window: int, title: str, depth: int = 0) -> int | None:
        if self._name_of(window) == title:
            return window
        if depth > 4:
            return None
        root, parent = ctypes.c_ulong(), ctypes.c_ulong()
        children = ctypes.POINTER(ctypes.c_ulong)()
        count = ctypes.c_uint()
        if not self._x11.XQueryTree(self._display, window, ctypes.byref(root),
                                    ctypes.byref(parent), ctypes.byref(children),
                                    ctypes.byref(count)):
            return None
        ids = [children[i] for i in range(count.value)]
        if children:
            self._x11.XFree(children)
        for child in ids:
            found = self._find(child, title, depth + 1)
            if found is not None:
                return found
        return None

    def set(self, title: str) -> None:
        """Retitle the window (or print the title when there is no X11 to retitle it with).

        A window the X server does not show yet (open3d maps it a few frames after it is
        made) keeps the title waiting for :meth:`retry`.
        """
        if title == self.current:
            return
        if self._x11 is None:
            self.current = title
            self.say(title)
            return
        if self.window is None:
            root = self._x11.XDefaultRootWindow(self._display)
            self.window = self._find(root, self.initial)
        if self.window is None:
            self.pending = title
            return
        self.current, self.pending = title, None
        raw = title.encode("utf-8")
        self._x11.XStoreName(self._display, self.window, raw)
        utf8 = self._x11.XInternAtom(self._display, b"UTF8_STRING", 0)
        net_name = self._x11.XInternAtom(self._display, b"_NET_WM_NAME", 0)
        self._x11.XChangeProperty(self._display, self.window, net_name, utf8, 8, 0, raw, len(raw))
        self._x11.XFlush(self._display)

    def retry(self) -> None:
        """Set a title that waited for the window to be shown (each frame, until it is)."""
        if self.pending is not None:
            self.set(self.pending)

    def get(self) -> str | None:
        """The window's WM_NAME as the X server has it (None without X11)."""
        if self._x11 is None or self.window is None:
            return None
        return self._name_of(self.window)


def check_display() -> None:
    """Refuse to start without a display: open3d would silently fall back to an invisible
    offscreen (EGL) context and the review loop would wait for a window nobody sees.

    Raises
    ------
    AutofdpError
        On Linux, with neither a Wayland nor a reachable X display.
    """
    if not sys.platform.startswith("linux") or os.environ.get("WAYLAND_DISPLAY"):
        return
    display = os.environ.get("DISPLAY")
    if not display:
        raise AutofdpError("cannot open the review window: no display (DISPLAY is not set; run "
                           "it on a desktop, with ssh -X, or under xvfb-run)")
    name = ctypes.util.find_library("X11")
    if not name:
        return  # cannot check; GLFW will say
    x11 = ctypes.cdll.LoadLibrary(name)
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = x11.XOpenDisplay(None)
    if not handle:
        raise AutofdpError(f"cannot open the review window: X display {display} cannot be "
                           "reached (is the X server running? check DISPLAY)")
    x11.XCloseDisplay(handle)
