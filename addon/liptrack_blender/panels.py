"""Sidebar panels in the Clip Editor and the 3D View (tab "Liptrack")."""

import bpy


def _draw(layout, context):
    s = context.scene.liptrack
    col = layout.column()
    col.prop(s, "clip")
    row = col.row(align=True)
    row.prop(s, "target")
    row.operator("liptrack.add_rig", text="", icon="ADD")
    col.prop(s, "mapping")
    if s.mapping == "CUSTOM":
        col.prop(s, "mapping_file")
    row = col.row(align=True)
    row.prop(s, "calibration_start")
    row.prop(s, "calibration_end")
    row = col.row(align=True)
    row.prop(s, "time_constant")
    row.prop(s, "damping")
    col.prop(s, "gains")
    col.prop(s, "mirrored")
    col.prop(s, "both_ways")
    row = col.row(align=True)
    row.prop(s, "feedback")
    sub = row.row()
    sub.enabled = s.feedback
    sub.prop(s, "threshold")
    col.separator()
    col.operator("liptrack.track", icon="TRACKING")
    row = col.row(align=True)
    row.operator("liptrack.calibrate")
    row.operator("liptrack.bake", icon="SHAPEKEY_DATA")
    row = col.row(align=True)
    row.operator("liptrack.clear")
    row.operator("liptrack.export", icon="EXPORT")
    row = col.row(align=True)
    row.operator("liptrack.write_tracks")
    row.operator("liptrack.camera", icon="CAMERA_DATA")
    row = col.row(align=True)
    row.prop(s, "live_port")
    row.operator("liptrack.live_link", text="Stop Live Link" if s.live else "Live Link", icon="LINKED")
    if s.status:
        col.label(text=s.status)


class CLIP_PT_liptrack(bpy.types.Panel):
    bl_label = "Liptrack"
    bl_space_type = "CLIP_EDITOR"
    bl_region_type = "UI"
    bl_category = "Liptrack"

    def draw(self, context):
        _draw(self.layout, context)


class VIEW3D_PT_liptrack(bpy.types.Panel):
    bl_label = "Liptrack"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Liptrack"

    def draw(self, context):
        _draw(self.layout, context)


CLASSES = (CLIP_PT_liptrack, VIEW3D_PT_liptrack)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
