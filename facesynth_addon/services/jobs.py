"""Long work in three steps: ``prepare`` (main thread: read Blender data into plain values),
``compute`` (the core; plain values only, so it may run in a worker thread) and ``apply``
(main thread: write the results into Blender data).

``JobOperator`` runs them synchronously in ``execute`` (scripts, batch, undo pushes) and, when
invoked from the UI with a window, as a modal operator: the computation runs in a thread,
the header shows its progress, Esc cancels it (the core's progress callback returns False and
the core raises ``Cancelled``) and nothing is changed. Every failure becomes
``self.report({'ERROR'}, message)``; no traceback reaches the artist.
"""
import threading
import traceback

import bpy

from .. import strings


class UserError(Exception):
    """A failure whose message is for the artist."""


def user_message(error):
    """The one line to show for an exception raised by the core or a service."""
    from ... import core  # noqa: F401  (make sure the package is importable)
    from ...core.errors import Cancelled, InputError

    if isinstance(error, Cancelled):
        return strings.JOB_CANCELLED
    if isinstance(error, (UserError, InputError, ValueError)):
        return str(error)
    if isinstance(error, MemoryError):  # (the core refuses a bake it knows will not fit; this is the rest)
        return strings.JOB_OUT_OF_MEMORY
    return strings.JOB_UNEXPECTED.format(kind=type(error).__name__, error=error)


class JobOperator:
    """Mix-in for operators with ``prepare``/``compute``/``apply`` (see the module doc)."""

    _timer = None
    _thread = None

    def prepare(self, context):
        raise NotImplementedError

    def compute(self, job, progress):
        raise NotImplementedError

    def apply(self, context, job, result):
        raise NotImplementedError

    def _fail(self, error):
        from ...core.errors import Cancelled

        if isinstance(error, Cancelled):
            self.report({"WARNING"}, strings.JOB_CANCELLED)
            return {"CANCELLED"}
        if not isinstance(error, (UserError, ValueError, MemoryError)):
            traceback.print_exc()
        self.report({"ERROR"}, user_message(error))
        return {"CANCELLED"}

    def execute(self, context):
        wm = context.window_manager
        try:
            job = self.prepare(context)
        except Exception as error:  # noqa: BLE001  (every failure is reported, none escapes)
            return self._fail(error)
        wm.progress_begin(0, 1000)
        try:
            def progress(fraction, text=""):
                wm.progress_update(int(1000 * max(0.0, min(1.0, fraction))))
                return True

            result = self.compute(job, progress)
            return self.apply(context, job, result)
        except Exception as error:  # noqa: BLE001
            return self._fail(error)
        finally:
            wm.progress_end()

    def invoke(self, context, event):
        if context.window is None or bpy.app.background:
            return self.execute(context)
        try:
            self._job = self.prepare(context)
        except Exception as error:  # noqa: BLE001
            return self._fail(error)
        self._state = {"fraction": 0.0, "text": "", "cancel": False, "result": None, "error": None}

        def progress(fraction, text=""):
            self._state["fraction"], self._state["text"] = fraction, text
            return not self._state["cancel"]

        def work():
            try:
                self._state["result"] = self.compute(self._job, progress)
            except Exception as error:  # noqa: BLE001
                self._state["error"] = error

        self._thread = threading.Thread(target=work, daemon=True)
        self._thread.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 1000)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _finish_modal(self, context):
        """Remove the timer, the progress bar and the header text (once; safe to call again)."""
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
            wm.progress_end()
        if context.area:
            context.area.header_text_set(None)

    def cancel(self, context):
        """Blender cancels the modal operator (the window closes, a file is loaded, the add-on is
        disabled): tell the computation to stop at its next progress report, drop its result
        unapplied, and remove the timer, progress bar and header text it would otherwise leak."""
        state = getattr(self, "_state", None)
        if state is not None:
            state["cancel"] = True
        self._finish_modal(context)

    def modal(self, context, event):
        if event.type == "ESC":
            self._state["cancel"] = True
        if event.type != "TIMER":  # the scene stays as it was until the results are applied
            return {"RUNNING_MODAL"}
        if self._thread.is_alive():
            context.window_manager.progress_update(int(1000 * self._state["fraction"]))
            if context.area:
                context.area.header_text_set(
                    strings.JOB_PROGRESS.format(text=self._state["text"], percent=100 * self._state["fraction"]))
            return {"RUNNING_MODAL"}
        self._finish_modal(context)
        if self._state["error"] is not None:
            return self._fail(self._state["error"])
        try:
            return self.apply(context, self._job, self._state["result"])
        except Exception as error:  # noqa: BLE001
            return self._fail(error)
