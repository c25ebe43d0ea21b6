"""The live refit while a point is dragged (issue 14): the previous fit, kept in Python.

Every fit (``facesynth.fit`` and each live step) leaves its ``core.fitting.FitResult`` here, keyed
by the head and the photo set; the next refit of that head and set starts from it
(``core.fitting.fit_and_deform(..., start=previous)``: the pose search and the stages are skipped,
the refinement starts from the previous cameras and points and lands where a cold fit lands),
and falls back to a cold fit when there is none (a file just opened, another head). The cache is
not in the .blend: a FitResult holds numpy arrays and the kept RBF system, and it is only a
starting point, never a result the file depends on.
"""
import time

#: (head session uid, set index) -> FitResult of the last fit of that head's set.
_RESULTS = {}
#: (head session uid) -> (Basis vertices, triangles) read once per drag (``end_drag`` drops it).
_MESHES = {}
#: Seconds of the last live refit steps (the tool's status line shows the latest).
TIMINGS = []
#: (read the scene, the core's fit, write the results) seconds of the same steps.
PHASES = []


def _key(head, set_index):
    return (int(head.session_uid), int(set_index))


def remember(head, set_index, job, result):
    """Keep ``result`` as the start of the next refit of ``head``'s set ``set_index``."""
    if job.get("refine", True):  # the warm start needs the refinement (core.fitting.fit)
        _RESULTS[_key(head, set_index)] = result


def previous(head, set_index):
    """The last fit of ``head``'s set ``set_index``, or None."""
    return _RESULTS.get(_key(head, set_index))


def forget(head=None):
    """Drop the kept fits (of one head, or all: a file loaded, the add-on disabled)."""
    _MESHES.clear()
    if head is None:
        _RESULTS.clear()
        return
    for key in [k for k in _RESULTS if k[0] == int(head.session_uid)]:
        del _RESULTS[key]


def end_drag():
    """A drag ended: the head's mesh is read again by the next refit (it may be edited now)."""
    _MESHES.clear()


def _mesh(head):
    from . import head as head_service

    key = int(head.session_uid)
    if key not in _MESHES:
        _MESHES[key] = (head_service.base_vertices(head), head_service.triangles(head.data)[0])
    return _MESHES[key]


def refit(context, head):
    """Refit ``head``'s active set now, warm when a previous fit is kept, and write the results
    (``operators.fit.apply_fit``: cameras, feature empties, the fitted shape key with
    ``foreach_set``). Returns the seconds it took. Raises what the fit raises (UserError,
    InputError) with the scene unchanged."""
    from ..operators import fit as fit_op
    from . import state as state_service

    started = time.perf_counter()
    settings = context.scene.facesynth
    head_state = state_service.state_for_head(context.scene, head)
    start = previous(head, head_state.active_set)
    job = fit_op.fit_job(context, head, settings.deform, settings.deform_target, settings.refine, start=start,
                         mesh=_mesh(head))
    read = time.perf_counter()
    outcome = fit_op.compute_fit(job)
    computed = time.perf_counter()
    fit_op.apply_fit(context, job, outcome)
    seconds = time.perf_counter() - started
    PHASES.append((read - started, computed - read, started + seconds - computed))
    del PHASES[:-50]
    TIMINGS.append(seconds)
    del TIMINGS[:-50]
    return seconds
