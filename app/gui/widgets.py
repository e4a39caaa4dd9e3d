"""Widget plumbing every tab shares: callbacks that run only for a user's event and turn an
error into a notification (:func:`user`, :func:`safe`), and the check in front of viser's
handler of a client's widget updates (:func:`guard_gui_updates`)."""

from __future__ import annotations

import inspect
import logging
import math

from viser import _messages

log = logging.getLogger("cobev.app")


def _tell(event, title: str, body: str) -> None:
    try:
        event.client.add_notification(title, body, auto_close_seconds=8.0, color="red")
    except Exception:  # noqa: BLE001 - a client that is leaving
        log.debug("notification to a closed client dropped")


def user(fn):
    """Wrap a widget callback: run only for events a user caused; an error becomes a
    notification and a log line, never an exception out of viser's callback."""

    def cb(event) -> None:
        if event.client is not None:
            safe(fn)(event)

    return cb


def safe(fn):
    """Wrap a button / command callback: an error becomes a notification and a log line."""

    def cb(event) -> None:
        try:
            fn(event)
        except Exception as exc:  # noqa: BLE001 - the server must survive any client value
            log.warning("GUI callback failed: %r", exc, exc_info=True)
            if getattr(event, "client", None) is not None:
                _tell(event, "Action failed", str(exc) or type(exc).__name__)

    return cb


def gui_value_refusal(impl, value, any_option: bool = False) -> str | None:
    """Why a value a client sent for a widget is refused (None: it is accepted): it must have
    the widget's type (a number for a number or a slider, finite, whole for an integer one,
    within its min..max; a bool for a checkbox; a text among a dropdown's options, any text
    with ``any_option``)."""
    current = impl.value
    props = impl.props
    if isinstance(current, bool):
        return None if isinstance(value, bool) else f"{str(value)[:40]!r} is not true / false"
    if isinstance(current, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{str(value)[:40]!r} is not a number"
        if not math.isfinite(value):
            return f"{value} is not a finite number"
        if isinstance(current, int) and value != int(value):
            return f"{value} is not a whole number"
        lo, hi = getattr(props, "min", None), getattr(props, "max", None)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            shown = "..".join("" if b is None else f"{b:g}" for b in (lo, hi))
            return f"{value:g} is outside {shown}"
        return None
    if isinstance(current, str):
        options = getattr(props, "options", None)
        if not isinstance(value, str):
            return f"{str(value)[:40]!r} is not text"
        if options is not None and not any_option and value not in options:
            return f"{value[:40]!r} is not one of its options"
    return None


def guard_gui_updates(client, gui, loose=()) -> bool:
    """Put a check in front of viser's handler of a client's widget updates (``gui`` is
    ``client.gui``): viser casts the value with the widget's type before any callback runs
    (``float('abc')`` raises there, ``str(None)`` passes as ``'None'``), so a value of the
    wrong type, not finite, out of range or not among a dropdown's options is refused here
    with a notification naming the widget, and viser never sees it. ``loose``: dropdowns whose
    options the server replaces as it goes (the scenario list grows, its ranks shift), where a
    text no longer among them is left to the callback (which ignores it). False where viser's
    handler is not found (then only the callbacks' own checks apply)."""
    loose_ids = {h._impl.uuid for h in loose}
    conn = getattr(client, "_websock_connection", None)
    handlers = getattr(conn, "_incoming_handlers", {}).get(_messages.GuiUpdateMessage, [])
    for k, handler in enumerate(handlers):
        if getattr(handler, "__self__", None) is not gui:
            continue

        async def checked(client_id, message, _inner=handler):
            try:
                handle = gui._gui_input_handle_from_uuid.get(message.uuid)
                why = None
                if handle is not None and isinstance(message.updates, dict):
                    impl = handle._impl
                    unknown = [k for k in message.updates if not hasattr(impl, str(k))]
                    if unknown:
                        why = f"unknown field {str(unknown[0])[:40]!r}"
                    elif "value" in message.updates and not impl.is_button:
                        why = gui_value_refusal(impl, message.updates["value"],
                                                any_option=message.uuid in loose_ids)
                elif handle is not None:
                    why = "malformed update"
            except Exception as exc:  # noqa: BLE001 - refuse what cannot even be checked
                why = f"malformed update ({type(exc).__name__})"
            if why is not None:
                label = getattr(getattr(handle, "_impl", None), "props", None)
                label = getattr(label, "label", None) or "a control"
                log.info("client %s: refused %s: %s", client_id, label, why)
                try:
                    client.add_notification("Value refused", f"{label}: {why}",
                                            auto_close_seconds=8.0, color="red")
                except Exception:  # noqa: BLE001
                    pass
                return
            try:
                out = _inner(client_id, message)
                if inspect.isawaitable(out):
                    await out
            except Exception as exc:  # noqa: BLE001 - viser's own handler failed on a value
                log.warning("widget update failed: %r", exc, exc_info=True)

        handlers[k] = checked
        return True
    return False
