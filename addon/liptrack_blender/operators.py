"""Operators: add the default rig, track (modal, ESC keeps the frames done), calibrate,
bake, clear, export, and write the control points as 2D tracks."""

import json
import time
from pathlib import Path

import bpy
from bpy_extras.io_utils import ExportHelper

from liptrack.errors import LiptrackError

from . import adapters
from .adapters import AddonError

#: What the operators report as one line: the core's user-facing errors, the extension's own,
#: and files the system refuses. (Anything else is a bug: Blender shows its traceback.)
USER_ERRORS = (LiptrackError, OSError)  # AddonError is one


def _settings(context):
    return context.scene.liptrack


def _target(settings):
    if settings.target is None or settings.target.type != "MESH":
        raise AddonError("choose the face mesh to animate (or add the default rig)")
    return settings.target


class _Reporting:
    """Operators report an AddonError, or any error of the core, as one line."""

    def run(self, context, work):
        try:
            return work(context)
        except USER_ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


class LIPTRACK_OT_add_rig(bpy.types.Operator, _Reporting):
    """Add the default head: shape keys for MPEG-4 FAPs, skin, lips, teeth and eyes"""

    bl_idname = "liptrack.add_rig"
    bl_label = "Add Default Rig"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return self.run(context, self._add)

    def _add(self, context):
        before = set(bpy.data.objects)
        bpy.ops.wm.usd_import(filepath=str(adapters.DEFAULT_RIG))
        added = [o for o in bpy.data.objects if o not in before]
        head = next((o for o in added if o.type == "MESH" and o.data.shape_keys), None)
        if head is None:
            raise AddonError(f"{adapters.DEFAULT_RIG}: no mesh with shape keys in the default rig")
        data = json.loads((adapters.RIGS / "default_head.rig.json").read_text())
        head[adapters.FEATURES_PROP] = json.dumps(data["featurePoints"])
        head[adapters.REFERENCES_PROP] = json.dumps(data["references"])
        _settings(context).target = head
        self.report({"INFO"}, f"added {head.name}: {len(head.data.shape_keys.key_blocks) - 1} shape keys")
        return {"FINISHED"}


class LIPTRACK_OT_track(bpy.types.Operator, _Reporting):
    """Track the lips in the Movie Clip (ESC stops and keeps the frames done)"""

    bl_idname = "liptrack.track"
    bl_label = "Track Clip"

    frames: bpy.props.IntProperty(
        name="Frames", default=0, min=0, description="Stop after this many frames (0: the whole clip)"
    )

    _job = None
    _timer = None
    _clip = None

    def _start(self, context):
        from liptrack.app.session import RunOptions, TrackJob, TrackOutputs
        from liptrack.io.footage import open_footage
        from liptrack.model.lipmodel import LipModel

        settings = _settings(context)
        clip = settings.clip
        footage = open_footage(adapters.footage_path(clip))
        animation = adapters.animation_params(settings)
        feedback = adapters.feedback_params(settings)
        model = caster = rig = None
        if feedback.enabled:
            target = _target(settings)
            rig = adapters.rig_from_object(target)
            model = LipModel.from_rig(rig, animation.mapping)
            caster = adapters.BVHCaster(target)
        options = RunOptions(animation=animation, feedback=feedback, both_ways=settings.both_ways)
        self._job = TrackJob(footage, options, TrackOutputs(), rig=rig, model=model, caster=caster)
        self._job.limit = self.frames  # stops as ESC does, keeping the frames done
        self._clip = clip
        # The core's loops are compiled on the first run after installing (numba; cached after).
        settings.status = f"tracking {clip.name}: starting (the first run compiles the tracker, about 10 s)"

    def _finish(self, context):
        run = self._job.result
        document = run.document
        adapters.store_document(self._clip, document)
        done = len(document["frames"])
        tracked = sum(f["status"] != "lost" for f in document["frames"])
        note = " (stopped: the frames done are kept)" if run.cancelled else ""
        _settings(context).status = f"{self._clip.name}: {tracked}/{done} frames tracked{note}"
        self.report({"WARNING" if run.warning else "INFO"}, run.warning or _settings(context).status)

    def execute(self, context):
        # Background mode (blender -b, the bpy module): no events, so the same job runs here
        # to the end, synchronously.
        def work(context):
            self._start(context)
            while not self._job.done:
                self._job.step(0.2)
            self._finish(context)
            return {"FINISHED"}

        return self.run(context, work)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        result = self.run(context, lambda c: self._start(c) or {"RUNNING_MODAL"})
        if result != {"RUNNING_MODAL"}:
            return result
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.progress_begin(0, self._job.frame_count)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.cancel()
        if event.type in ("TIMER", "ESC"):
            try:
                self._job.step(0.04)  # a slice short enough for the UI to stay responsive
            except Exception as exc:
                self._end(context)
                self.report({"ERROR"}, f"tracking failed: {exc}")
                return {"CANCELLED"}
            settings = _settings(context)
            settings.status = f"tracking {self._clip.name}: {self._job.frames_done}/{self._job.frame_count}"
            context.window_manager.progress_update(self._job.frames_done)
            context.area.tag_redraw() if context.area else None
            if self._job.done:
                self._end(context)
                self._finish(context)
                return {"FINISHED"}
        return {"PASS_THROUGH"}

    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()


class LIPTRACK_OT_calibrate(bpy.types.Operator, _Reporting):
    """Recompute the neutral, the FAPs and the weights of the track from the calibration frames"""

    bl_idname = "liptrack.calibrate"
    bl_label = "Calibrate Neutral"

    def execute(self, context):
        def work(context):
            from liptrack.model.faps import recalibrate

            settings = _settings(context)
            document = adapters.load_document(settings.clip)
            recalibrate(document, adapters.animation_params(settings))
            adapters.store_document(settings.clip, document)
            first, last = document["calibration"]["frames"]
            self.report({"INFO"}, f"neutral: frames {first}-{last}")
            return {"FINISHED"}

        return self.run(context, work)


class LIPTRACK_OT_bake(bpy.types.Operator, _Reporting):
    """Bake the track's weights as shape-key f-curves on the face, clip frames at scene frames"""

    bl_idname = "liptrack.bake"
    bl_label = "Bake Shape Keys"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        def work(context):
            settings = _settings(context)
            target = _target(settings)
            t0 = time.perf_counter()
            count = adapters.bake_weights(
                target, adapters.load_document(settings.clip), settings.clip, context.scene
            )
            self.report(
                {"INFO"}, f"baked {count} frames onto {target.name} in {time.perf_counter() - t0:.3f} s"
            )
            return {"FINISHED"}

        return self.run(context, work)


class LIPTRACK_OT_clear(bpy.types.Operator, _Reporting):
    """Remove the baked animation from the face"""

    bl_idname = "liptrack.clear"
    bl_label = "Clear Animation"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return self.run(context, lambda c: adapters.clear_animation(_target(_settings(c))) or {"FINISHED"})


class LIPTRACK_OT_export(bpy.types.Operator, ExportHelper, _Reporting):
    """Export the face animated by the track: USD, glTF (.glb, .gltf) or MPEG-4 .fap"""

    bl_idname = "liptrack.export"
    bl_label = "Export Animation"
    filename_ext = ".glb"
    filter_glob: bpy.props.StringProperty(
        default="*.usd;*.usda;*.usdc;*.glb;*.gltf;*.fap", options={"HIDDEN"}
    )

    def execute(self, context):
        def work(context):
            from liptrack.io.export import GLTF_SUFFIXES, USD_SUFFIXES, Animation, write_animation
            from liptrack.io.fapfile import fap_stream, write_fap

            settings = _settings(context)
            document = adapters.load_document(settings.clip)
            path = Path(self.filepath)
            suffix = path.suffix.lower()
            if suffix == ".fap":
                write_fap(path, fap_stream(document, Path(document["source"]).stem))
            elif suffix in GLTF_SUFFIXES or suffix in USD_SUFFIXES:
                # (USD needs usd-core's pxr next to Blender.)
                rig = adapters.rig_from_object(_target(settings))
                write_animation(path, rig, Animation.from_document(document))
            else:
                raise AddonError(
                    f"{path}: unknown export type '{suffix}' (use .usd, .usda, .usdc, .glb, .gltf, .fap)"
                )
            self.report({"INFO"}, f"wrote {path}")
            return {"FINISHED"}

        return self.run(context, work)


class LIPTRACK_OT_write_tracks(bpy.types.Operator, _Reporting):
    """Write the control points as 2D tracks on the clip, for Blender's own tracking tools"""

    bl_idname = "liptrack.write_tracks"
    bl_label = "Write 2D Tracks"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        def work(context):
            settings = _settings(context)
            count = adapters.write_tracks(settings.clip, adapters.load_document(settings.clip))
            self.report({"INFO"}, f"{count} markers on {settings.clip.name}")
            return {"FINISHED"}

        return self.run(context, work)


class LIPTRACK_OT_camera(bpy.types.Operator, _Reporting):
    """Add the camera the feedback loop aligned on the neutral, with the clip as background"""

    bl_idname = "liptrack.camera"
    bl_label = "Add Aligned Camera"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        def work(context):
            settings = _settings(context)
            camera = adapters.load_document(settings.clip).get("feedback", {}).get("camera")
            if not camera:
                raise AddonError("the track has no aligned camera: track with the feedback loop on")
            adapters.camera_object(_target(settings), camera, settings.clip, context.scene)
            return {"FINISHED"}

        return self.run(context, work)


class LIPTRACK_OT_live_link(bpy.types.Operator, _Reporting):
    """Drive the face's shape keys from a live FAP stream (liptrack live); again to stop"""

    bl_idname = "liptrack.live_link"
    bl_label = "Live Link"

    def execute(self, context):
        def work(context):
            settings = _settings(context)
            if _live["receiver"] is not None:
                stop_live(settings)
                self.report({"INFO"}, "live link stopped")
                return {"FINISHED"}
            if bpy.app.background:
                raise AddonError(
                    "the live link needs Blender's interface (timers do not run in background mode)"
                )
            from liptrack.app.live import Receiver

            target = _target(settings)
            _live.update(receiver=Receiver(port=settings.live_port, host="0.0.0.0"), target=target.name)
            _live["mapping"] = adapters.mapping(settings)
            settings.live = True
            bpy.app.timers.register(_live_tick, first_interval=0.01)
            self.report({"INFO"}, f"live link: listening on port {settings.live_port}")
            return {"FINISHED"}

        return self.run(context, work)


_live: dict = {"receiver": None, "target": None, "mapping": None, "shown": None}


def _live_tick():
    """Timer: read what arrived, show the newest frame (a slow UI skips frames, the
    receiver still holds every one); keeps running while the link is on."""
    receiver = _live["receiver"]
    if receiver is None:
        return None
    receiver.poll()
    obj = bpy.data.objects.get(_live["target"])
    if obj is not None and receiver.newest is not None and receiver.newest[0] != _live["shown"]:
        frame, faps = receiver.newest
        adapters.apply_faps(obj, faps, _live["mapping"])
        _live["shown"] = frame
        bpy.context.scene.liptrack.status = f"live: frame {frame}"
    return 1 / 60


def stop_live(settings=None):
    receiver = _live["receiver"]
    if receiver is not None:
        receiver.socket.close()
    _live.update(receiver=None, target=None, mapping=None, shown=None)
    if bpy.app.timers.is_registered(_live_tick):
        bpy.app.timers.unregister(_live_tick)
    if settings is not None:
        settings.live = False


CLASSES = (
    LIPTRACK_OT_add_rig,
    LIPTRACK_OT_track,
    LIPTRACK_OT_calibrate,
    LIPTRACK_OT_bake,
    LIPTRACK_OT_clear,
    LIPTRACK_OT_export,
    LIPTRACK_OT_write_tracks,
    LIPTRACK_OT_camera,
    LIPTRACK_OT_live_link,
)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    stop_live()
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
