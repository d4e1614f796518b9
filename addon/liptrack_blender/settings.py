"""What the panels show and the operators read: one PropertyGroup on the scene."""

import bpy

from liptrack.app.live import LIVE_PORT
from liptrack.loop.feedback import FeedbackParams
from liptrack.model.dynamics import DAMPING, TIME_CONSTANT

DEFAULT_THRESHOLD = FeedbackParams().threshold  # the core's defaults, not copies

MAPPINGS = [
    ("DEFAULT", "Default rig", "The default head's keys: a key per FAP direction"),
    ("ARKIT", "ARKit-style", "jawOpen, mouthSmileLeft ...: for rigs named the ARKit way"),
    ("CUSTOM", "Custom table", "A liptrack.mapping/1 JSON table for the target's own keys"),
]


class LiptrackSettings(bpy.types.PropertyGroup):
    clip: bpy.props.PointerProperty(name="Movie Clip", type=bpy.types.MovieClip)
    target: bpy.props.PointerProperty(
        name="Face",
        type=bpy.types.Object,
        description="The mesh whose shape keys are baked (and ray cast by the feedback loop)",
        poll=lambda self, obj: obj.type == "MESH",
    )
    mapping: bpy.props.EnumProperty(name="Mapping", items=MAPPINGS, default="DEFAULT")
    mapping_file: bpy.props.StringProperty(name="Table", subtype="FILE_PATH")
    calibration_start: bpy.props.IntProperty(
        name="Neutral from",
        default=-1,
        min=-1,
        description="First neutral (closed mouth) frame; -1: automatic",
    )
    calibration_end: bpy.props.IntProperty(name="to", default=-1, min=-1)
    time_constant: bpy.props.FloatProperty(
        name="Time constant", default=TIME_CONSTANT, min=0.0, max=1.0, unit="TIME_ABSOLUTE"
    )
    damping: bpy.props.FloatProperty(name="Damping", default=DAMPING, min=0.05, max=5.0)
    gains: bpy.props.StringProperty(
        name="Gains", description="Per-channel gain, e.g. fap03_open_jaw=1.2, jawOpen=0.9"
    )
    mirrored: bpy.props.BoolProperty(name="Mirrored (selfie)", default=False)
    both_ways: bpy.props.BoolProperty(
        name="Both ways",
        default=False,
        description="Also look at every frame mirrored and average the two mouths: "
        "nearer the lips on most faces, a second tracking run a frame",
    )
    feedback: bpy.props.BoolProperty(name="Feedback loop", default=True)
    threshold: bpy.props.FloatProperty(name="Threshold (MNS)", default=DEFAULT_THRESHOLD, min=0.01, max=5.0)
    status: bpy.props.StringProperty(name="Status", default="")
    live_port: bpy.props.IntProperty(name="Port", default=LIVE_PORT, min=1024, max=65535)
    live: bpy.props.BoolProperty(name="Live", default=False, description="The live link is receiving")


def register():
    bpy.utils.register_class(LiptrackSettings)
    bpy.types.Scene.liptrack = bpy.props.PointerProperty(type=LiptrackSettings)


def unregister():
    del bpy.types.Scene.liptrack
    bpy.utils.unregister_class(LiptrackSettings)
