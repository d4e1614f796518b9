"""Liptrack for Blender: track a Movie Clip, bake MPEG-4 FAP shape keys onto a face, correct by
ray cast, export USD, glTF and .fap. A thin layer over the bpy-free core (the ``liptrack``
wheel bundled with the extension): it adapts Blender data in and out and re-implements
nothing. Works installed as ``bl_ext.<repo>.liptrack``: only relative imports here."""

from . import operators, overlay, panels, settings

_MODULES = (settings, operators, panels)


def register():
    for module in _MODULES:
        module.register()
    overlay.register()  # only with a screen: nothing is drawn in background mode


def unregister():
    overlay.unregister()
    for module in reversed(_MODULES):
        module.unregister()
