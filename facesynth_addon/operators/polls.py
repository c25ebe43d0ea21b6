"""Poll checks the expression, animation and export operators share; each sets the tooltip's
reason when the operator is greyed out (a bare False leaves the artist with "context is incorrect")."""
from .. import strings
from ..services import animation


def active_shape_keys(cls, context):
    """The active object is a mesh with shape keys (the captured expressions)."""
    if animation.shape_keys(context.active_object) is None:
        cls.poll_message_set(strings.POLL_NO_SHAPE_KEYS)
        return False
    return True


def active_mesh(cls, context):
    """The active object is a mesh (the head; not a photo's camera or image plane's empty)."""
    obj = context.active_object
    if obj is None or obj.type != "MESH":
        cls.poll_message_set(strings.POLL_NO_ACTIVE_MESH)
        return False
    return True
