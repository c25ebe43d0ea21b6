"""Lays out what ``content.py`` says a panel shows, in a ``UILayout``: the one place that draws."""
from . import content


def draw(layout, items):
    """Add ``items`` (``content.Label``, ``Prop``, ``Search``, ``Op``, ``Thumb``, ``UIList``, ``Group``) to ``layout``."""
    for item in items:
        if isinstance(item, content.Group):
            sub = getattr(layout, item.kind)(align=item.align) if item.kind != "box" else layout.box()
            sub.enabled = item.enabled
            sub.alert = item.alert
            draw(sub, item.items)
        elif isinstance(item, content.Label):
            if item.alert:
                sub = layout.row()
                sub.alert = True
                sub.label(text=item.text, icon=item.icon)
            else:
                layout.label(text=item.text, icon=item.icon)
        elif isinstance(item, content.Prop):
            kwargs = {"expand": item.expand}
            if item.text is not None:
                kwargs["text"] = item.text
            layout.prop(item.data, item.name, **kwargs)
        elif isinstance(item, content.Search):
            kwargs = {} if item.text is None else {"text": item.text}
            layout.prop_search(item.data, item.name, item.search_data, item.search_name, **kwargs)
        elif isinstance(item, content.Op):
            kwargs = {"icon": item.icon}
            if item.text is not None:
                kwargs["text"] = item.text
            button = layout.operator(item.idname, **kwargs)
            for name, value in item.props:
                setattr(button, name, value)
        elif isinstance(item, content.Thumb):
            layout.template_icon(icon_value=item.image.preview_ensure().icon_id, scale=2.0)
        elif isinstance(item, content.UIList):
            layout.template_list(item.list_type, "", item.data, item.prop, item.active_data, item.active_prop,
                                 rows=item.rows)
        else:
            raise TypeError(f"not a panel item: {item!r}")
