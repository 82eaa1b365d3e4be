"""The Blender Cycles worker: runs in Blender's own Python 3.11 environment (bpy from PyPI), never in chocaff's.

Why a separate process and environment: bpy pins numpy below 2 and is one big
extension module holding global state (the current file, its scenes, images and
node trees). chocaff keeps numpy 2, so it talks to this script over a pipe, and
every frame starts from Blender's factory settings with an empty file, so nothing
(materials, images, the seed, render settings) leaks from one frame into the next.

Protocol (one JSON object per line; requests on stdin, replies on the original stdout,
which is kept aside at start-up: Blender's own log lines go to stderr):
    -> {"cmd": "render", "scene": "<dir>/scene.json", "out": "<dir>/out.npz"}
    <- {"ok": true, "seconds": s}      or {"ok": false, "error": "<one line>"}
    -> {"cmd": "ping"}                 <- {"ok": true, "blender": "5.0.1", ...}
    -> {"cmd": "quit"} or EOF          the worker exits 0
`scene.json` (written by `renderers.cycles.protocol`) names a `meshes.npz` beside it
and image files; `out.npz` gets float32 arrays:
    rgba    (H, W, 4) Combined, film transparent, straight alpha, linear (Rec.709 primaries)
    catcher (H, W, 3) Shadow Catcher pass: the factor to multiply the photo by
    index   (H, W)    Object Index pass of a 1-sample, centre-sampled render (0 = nothing)
(only `index` when the scene's render options say "index_only": the cheap silhouette check).
Imports only bpy, numpy, OpenEXR and the standard library.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
import traceback

import numpy as np

PROTOCOL_VERSION = 2


# --------------------------------------------------------------------------- camera


def camera_settings(fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> dict:
    """Blender camera + render settings that reproduce an OpenCV pinhole camera exactly (pure).

    Blender's view plane (BKE_camera_params_compute_viewplane) with sensor fit HORIZONTAL spans
    `width` pixels of width 1 and `height` pixels of height ycor = aspect_y / aspect_x; its focal
    length in x pixels is lens * width / sensor_width and in y pixels that divided by ycor, so
    ycor = fx / fy. Shifts are in units of the width: the principal point sits at
    width/2 - shift_x * width and (from the top) height/2 + shift_y * width / ycor.
    Blender wants pixel aspects >= 1, so the smaller one is 1."""
    ycor = fx / fy
    ax, ay = (1.0, ycor) if ycor >= 1.0 else (1.0 / ycor, 1.0)
    sensor = 36.0
    return {
        "sensor_fit": "HORIZONTAL", "sensor_width": sensor, "lens": fx * sensor / width,
        "shift_x": (width / 2.0 - cx) / width, "shift_y": (cy - height / 2.0) * ycor / width,
        "pixel_aspect_x": ax, "pixel_aspect_y": ay, "resolution_x": int(width), "resolution_y": int(height),
    }


# --------------------------------------------------------------------------- scene building


def _mesh_object(bpy, name: str, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray | None, smooth: bool,
                 corner_uv: np.ndarray | None = None, corner_colour: np.ndarray | None = None,
                 face_material: np.ndarray | None = None):
    """A mesh object; `uv` per vertex, or `corner_uv` / `corner_colour` per face corner (loop) and
    `face_material` per face (the arm's per-frame look: the vertices stay merged, so smooth shading holds)."""
    me = bpy.data.meshes.new(name)
    nv, nf = len(vertices), len(faces)
    me.vertices.add(nv)
    me.vertices.foreach_set("co", np.ascontiguousarray(vertices, np.float32).ravel())
    me.loops.add(nf * 3)
    me.loops.foreach_set("vertex_index", np.ascontiguousarray(faces, np.int32).ravel())
    me.polygons.add(nf)
    me.polygons.foreach_set("loop_start", np.arange(0, nf * 3, 3, dtype=np.int32))
    if uv is not None:
        layer = me.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.ascontiguousarray(uv[faces.ravel()], np.float32).ravel())
    if corner_uv is not None:
        layer = me.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.ascontiguousarray(corner_uv, np.float32).ravel())
    if corner_colour is not None:
        col = me.color_attributes.new(name="Col", type="FLOAT_COLOR", domain="CORNER")
        rgba = np.concatenate([np.asarray(corner_colour, np.float32), np.ones((len(corner_colour), 1), np.float32)], 1)
        col.data.foreach_set("color", np.ascontiguousarray(rgba).ravel())
    if face_material is not None:
        me.polygons.foreach_set("material_index", np.ascontiguousarray(face_material, np.int32))
    me.update(calc_edges=True)
    if smooth:
        me.shade_smooth()
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _principled(bpy, name: str, m: dict, base_dir: str):
    """A Principled BSDF material from the protocol's material record (see protocol.material_record)."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    inp = bsdf.inputs
    inp["Base Color"].default_value = (*[float(c) for c in m.get("base_color", (0.8, 0.8, 0.8))[:3]], 1.0)
    inp["Roughness"].default_value = float(m.get("roughness", 0.5))
    inp["Metallic"].default_value = float(m.get("metallic", 0.0))
    inp["IOR"].default_value = float(m.get("ior", 1.5))
    inp["Transmission Weight"].default_value = float(m.get("transmission", 0.0))
    inp["Coat Weight"].default_value = float(m.get("coat", 0.0))
    sss = m.get("subsurface")
    if sss:
        inp["Subsurface Weight"].default_value = float(sss.get("weight", 1.0))
        inp["Subsurface Radius"].default_value = [float(r) for r in sss.get("radius", (1.0, 0.2, 0.1))]
        inp["Subsurface Scale"].default_value = float(sss.get("scale_m", 0.01))
    tex = m.get("texture")
    if tex:  # the raster path's own procedural texture image on the mesh's UVs
        node = nt.nodes.new("ShaderNodeTexImage")
        node.image = bpy.data.images.load(os.path.join(base_dir, tex), check_existing=False)
        node.interpolation = "Linear"
        nt.links.new(node.outputs["Color"], inp["Base Color"])
        if m.get("vertex_colour"):  # the arm's look: texture x the corner colour attribute (linear)
            attr = nt.nodes.new("ShaderNodeAttribute")
            attr.attribute_name = "Col"
            mul = nt.nodes.new("ShaderNodeMix")
            mul.data_type = "RGBA"
            mul.blend_type = "MULTIPLY"
            mul.inputs["Factor"].default_value = 1.0
            nt.links.new(node.outputs["Color"], mul.inputs["A"])
            nt.links.new(attr.outputs["Color"], mul.inputs["B"])
            nt.links.new(mul.outputs["Result"], inp["Base Color"])
    for role in ("normal", "roughness"):  # a scan's own maps on the same UVs: data, not colour
        file = m.get(f"{role}_texture")
        if not file:
            continue
        node = nt.nodes.new("ShaderNodeTexImage")
        node.image = bpy.data.images.load(os.path.join(base_dir, file), check_existing=False)
        node.image.colorspace_settings.name = "Non-Color"
        node.interpolation = "Linear"
        if role == "normal":
            nmap = nt.nodes.new("ShaderNodeNormalMap")
            nt.links.new(node.outputs["Color"], nmap.inputs["Color"])
            nt.links.new(nmap.outputs["Normal"], inp["Normal"])
        else:
            nt.links.new(node.outputs["Color"], inp["Roughness"])
    tone = m.get("tone_variation")
    if tone and not tex:  # skin: low-frequency multiplicative variation of the base colour
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = float(tone.get("scale", 40.0))
        noise.inputs["Detail"].default_value = 3.0
        mix = nt.nodes.new("ShaderNodeMix")
        mix.data_type = "RGBA"
        mix.blend_type = "MULTIPLY"
        mix.inputs["Factor"].default_value = float(tone.get("amount", 0.25))
        mix.inputs["A"].default_value = inp["Base Color"].default_value
        ramp = nt.nodes.new("ShaderNodeMapRange")
        ramp.inputs["To Min"].default_value = 0.75
        ramp.inputs["To Max"].default_value = 1.25
        nt.links.new(noise.outputs["Fac"], ramp.inputs["Value"])
        nt.links.new(ramp.outputs["Result"], mix.inputs["B"])
        nt.links.new(mix.outputs["Result"], inp["Base Color"])
    return mat


def _world(bpy, scene, spec: dict, base_dir: str) -> None:
    """World shader: the photo for camera rays and for rays that only passed through glass (so glass refracts
    the photo, taken as infinitely far: its window coordinates); the environment for every other ray: an
    equirectangular image (a camera-frame ray turned by the 3x3 `matrix` into the image's frame, z up), times
    `tint` x `strength`, or a uniform `colour` x `strength`."""
    world = bpy.data.worlds.new("world")
    scene.world = world
    world.use_nodes = True
    nt = world.node_tree
    nodes, links = nt.nodes, nt.links
    bg = nodes["Background"]
    out = nodes["World Output"]
    env = spec.get("environment") or {}
    if env.get("image"):
        coord = nodes.new("ShaderNodeTexCoord")
        mapping = nodes.new("ShaderNodeMapping")
        mapping.vector_type = "VECTOR"
        mapping.inputs["Rotation"].default_value = _mathutils().Matrix(env["matrix"]).to_euler("XYZ")
        tex = nodes.new("ShaderNodeTexEnvironment")
        tex.image = bpy.data.images.load(os.path.join(base_dir, env["image"]), check_existing=False)
        links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
        tint = nodes.new("ShaderNodeMix")
        tint.data_type = "RGBA"
        tint.blend_type = "MULTIPLY"
        tint.inputs["Factor"].default_value = 1.0
        tint.inputs["B"].default_value = (*[float(c) for c in env.get("tint", (1.0, 1.0, 1.0))[:3]], 1.0)
        links.new(tex.outputs["Color"], tint.inputs["A"])
        links.new(tint.outputs["Result"], bg.inputs["Color"])
    else:
        bg.inputs["Color"].default_value = (*[float(c) for c in env.get("colour", (0.5, 0.5, 0.5))[:3]], 1.0)
    bg.inputs["Strength"].default_value = float(env.get("strength", 1.0))
    # importance-sample an environment image (at a modest map size); a uniform colour needs no map
    world.cycles.sampling_method = "MANUAL" if env.get("image") else "NONE"
    world.cycles.sample_map_resolution = 256
    photo = spec.get("photo")
    if not photo:
        links.new(bg.outputs["Background"], out.inputs["Surface"])
        return
    img = nodes.new("ShaderNodeTexImage")
    img.image = bpy.data.images.load(os.path.join(base_dir, photo), check_existing=False)
    img.extension = "EXTEND"
    links.new(_photo_uv(nodes, links, spec["camera"]), img.inputs["Vector"])
    shown = nodes.new("ShaderNodeBackground")
    links.new(img.outputs["Color"], shown.inputs["Color"])
    # camera rays and rays leaving through glass (transmission) see the photo; reflections and light see the env
    lp = nodes.new("ShaderNodeLightPath")
    same = nodes.new("ShaderNodeMath")
    same.operation = "MAXIMUM"
    links.new(lp.outputs["Is Camera Ray"], same.inputs[0])
    links.new(lp.outputs["Is Transmission Ray"], same.inputs[1])
    mix = nodes.new("ShaderNodeMixShader")
    links.new(same.outputs["Value"], mix.inputs["Fac"])
    links.new(bg.outputs["Background"], mix.inputs[1])
    links.new(shown.outputs["Background"], mix.inputs[2])
    links.new(mix.outputs["Shader"], out.inputs["Surface"])


def _photo_uv(nodes, links, cam: dict):
    """The photo's texture coordinate for a world ray (direction d, camera frame, OpenGL axes): where the pinhole
    camera would see d, u = (fx dx / -dz + cx) / W and v = 1 - (fy dy / dz + cy) / H (images start at the bottom
    in Blender). The Window coordinate does not do this for world rays in Cycles, so the nodes compute it."""
    w, h = float(cam["width"]), float(cam["height"])
    coord = nodes.new("ShaderNodeTexCoord")  # Generated, in the world shader: the ray direction
    sep = nodes.new("ShaderNodeSeparateXYZ")
    links.new(coord.outputs["Generated"], sep.inputs[0])
    out = []
    for comp, scale, offset in (("X", -float(cam["fx"]) / w, float(cam["cx"]) / w),
                                ("Y", -float(cam["fy"]) / h, 1.0 - float(cam["cy"]) / h)):
        div = nodes.new("ShaderNodeMath")
        div.operation = "DIVIDE"
        links.new(sep.outputs[comp], div.inputs[0])
        links.new(sep.outputs["Z"], div.inputs[1])
        lin = nodes.new("ShaderNodeMath")
        lin.operation = "MULTIPLY_ADD"
        links.new(div.outputs[0], lin.inputs[0])
        lin.inputs[1].default_value, lin.inputs[2].default_value = scale, offset
        out.append(lin)
    comb = nodes.new("ShaderNodeCombineXYZ")
    links.new(out[0].outputs[0], comb.inputs["X"])
    links.new(out[1].outputs[0], comb.inputs["Y"])
    return comb.outputs[0]


def _sun(bpy, scene, i: int, light: dict) -> None:
    data = bpy.data.lights.new(f"sun{i}", type="SUN")
    data.energy = float(light["strength"])
    data.color = [float(c) for c in light["colour"][:3]]
    data.angle = math.radians(float(light.get("angle_deg", 3.0)))  # soft shadows
    if not light.get("shadows", True):
        data.use_shadow = False
    obj = bpy.data.objects.new(f"sun{i}", data)
    obj.matrix_world = _mathutils().Matrix(_pose_along(np.asarray(light["direction"], float)).tolist())
    scene.collection.objects.link(obj)


def _mathutils():
    import mathutils

    return mathutils


def _pose_along(direction: np.ndarray) -> np.ndarray:
    """A pose whose -z axis points along `direction` (Blender lights shine along their local -z)."""
    z = -direction / np.linalg.norm(direction)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.95 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, np.cross(z, x), z
    return m


def _plane_object(bpy, spec: dict):
    """The support plane as a square shadow catcher, `size_m` wide, centred on `point`."""
    n = np.asarray(spec["normal"], float)
    n /= np.linalg.norm(n)
    p = np.asarray(spec["point"], float)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    h = 0.5 * float(spec.get("size_m", 6.0))
    verts = np.array([p + h * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    obj = _mesh_object(bpy, "support_plane", verts, faces, None, False)
    obj.is_shadow_catcher = True
    # it catches shadows for the photo and nothing else: no light bounces off it onto the meshes and it hides
    # none of the environment from them (the photo's table is not the map's ground; the raster path and Cycles
    # light the meshes with the same environment)
    obj.visible_diffuse = obj.visible_glossy = obj.visible_transmission = False
    obj.visible_volume_scatter = obj.visible_shadow = False
    return obj


def build_scene(bpy, spec: dict, base_dir: str) -> None:
    """Populate the (empty, factory) file from the scene spec. The camera sits at the origin with Blender's
    camera axes, which are OpenGL's, so every pose in the spec (camera_from_mesh, OpenGL) is used as is."""
    mu = _mathutils()
    scene = bpy.context.scene
    cam_spec = spec["camera"]
    cs = camera_settings(cam_spec["fx"], cam_spec["fy"], cam_spec["cx"], cam_spec["cy"], cam_spec["width"],
                         cam_spec["height"])
    cam_data = bpy.data.cameras.new("camera")
    cam_data.sensor_fit = cs["sensor_fit"]
    cam_data.sensor_width = cs["sensor_width"]
    cam_data.lens = cs["lens"]
    cam_data.shift_x, cam_data.shift_y = cs["shift_x"], cs["shift_y"]
    cam_data.clip_start = float(cam_spec.get("znear", 0.01))
    cam_data.clip_end = float(cam_spec.get("zfar", 20.0))
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = cs["resolution_x"], cs["resolution_y"], 100
    r.pixel_aspect_x, r.pixel_aspect_y = cs["pixel_aspect_x"], cs["pixel_aspect_y"]

    arrays = np.load(os.path.join(base_dir, spec["meshes"]))
    for i, m in enumerate(spec["objects"]):
        uv = arrays[m["uv"]] if m.get("uv") else None
        look = {k: arrays[m[k]] for k in ("corner_uv", "corner_colour", "face_material") if m.get(k)}
        obj = _mesh_object(bpy, m["name"], arrays[m["vertices"]], arrays[m["faces"]], uv, bool(m.get("smooth")),
                           **look)
        obj.matrix_world = mu.Matrix(np.asarray(m["camera_from_mesh"], float).tolist())
        obj.pass_index = int(m["pass_index"])
        for j, mat in enumerate(m.get("materials") or [m["material"]]):  # the arm's look: one per face group
            obj.data.materials.append(_principled(bpy, f"mat{i}_{j}", mat, base_dir))
    for i, light in enumerate(spec.get("lights", [])):
        _sun(bpy, scene, i, light)
    if spec.get("support_plane"):
        _plane_object(bpy, spec["support_plane"])
    _world(bpy, scene, spec, base_dir)


def configure_render(bpy, scene, opts: dict, *, index_pass: bool) -> None:
    """Cycles settings for the beauty render, or for the 1-sample, centre-sampled index render."""
    r = scene.render
    r.engine = "CYCLES"
    c = scene.cycles
    device = opts.get("device", "CPU").upper()
    if device != "CPU":
        prefs = bpy.context.preferences.addons["cycles"].preferences
        prefs.compute_device_type = device  # CUDA / OPTIX / HIP / METAL / ONEAPI
        prefs.get_devices()
        if not any(d.type == device for d in prefs.devices):
            raise RuntimeError(f"no {device} device available to Cycles")
        for d in prefs.devices:
            d.use = d.type == device
        c.device = "GPU"
    else:
        c.device = "CPU"
    c.seed = int(opts.get("seed", 0))
    c.use_animated_seed = False
    c.use_adaptive_sampling = False  # a fixed sample count: cost and noise do not depend on timing
    threads = int(opts.get("threads", 0))
    r.threads_mode = "FIXED" if threads > 0 else "AUTO"
    if threads > 0:
        r.threads = threads
    r.film_transparent = True
    scene.view_settings.view_transform = "Standard"  # linear in, sRGB out, no filmic tone curve
    scene.view_settings.look = "None"
    vl = scene.view_layers[0]
    if index_pass:
        c.samples = 1
        c.use_denoising = False
        c.pixel_filter_type = "BOX"
        c.filter_width = 0.01  # every sample at the pixel centre, as the exact label renderer samples
        c.max_bounces = 0
        vl.use_pass_combined = False
        vl.use_pass_object_index = True
        scene.world = None  # no light needed; building the world's importance map would cost seconds
        for obj in scene.objects:
            if obj.name == "support_plane":
                obj.hide_render = True
    else:
        c.samples = int(opts.get("samples", 16))
        c.use_denoising = bool(opts.get("denoise", True))
        if c.use_denoising:
            c.denoiser = "OPENIMAGEDENOISE"
        c.pixel_filter_type = "BLACKMAN_HARRIS"
        c.filter_width = 1.5
        c.max_bounces = int(opts.get("max_bounces", 12))
        c.transmission_bounces = max(int(opts.get("max_bounces", 12)), 8)
        vl.cycles.use_pass_shadow_catcher = True
    im = r.image_settings
    im.media_type = "MULTI_LAYER_IMAGE"
    im.file_format = "OPEN_EXR_MULTILAYER"
    im.color_depth = "32"
    im.exr_codec = "ZIP"


def read_exr_passes(path: str) -> dict[str, np.ndarray]:
    """Multilayer EXR -> {pass name: (H, W, C) float32}, channel order R,G,B,A / X / V."""
    import OpenEXR

    groups: dict[str, dict[str, np.ndarray]] = {}
    with OpenEXR.File(path, separate_channels=True) as f:  # Blender writes one part per pass
        for part in f.parts:
            for full, ch in part.channels.items():
                layer_pass, _, comp = full.rpartition(".")
                name = layer_pass.split(".")[-1] if layer_pass else full
                groups.setdefault(name, {})[comp] = np.asarray(ch.pixels, np.float32)
    order = "RGBAXYZV"
    return {k: np.stack([v[c] for c in sorted(v, key=lambda s: order.find(s) if s in order else 99)], axis=-1)
            for k, v in groups.items()}


def render_frame(bpy, scene_path: str, out_path: str) -> None:
    base_dir = os.path.dirname(os.path.abspath(scene_path))
    with open(scene_path) as f:
        spec = json.load(f)
    if int(spec.get("version", 0)) != PROTOCOL_VERSION:
        raise RuntimeError(f"scene protocol version {spec.get('version')} (this worker speaks {PROTOCOL_VERSION})")
    opts = spec.get("render", {})
    results: dict[str, np.ndarray] = {}
    with tempfile.TemporaryDirectory(prefix="chocaff-cycles-") as tmp:
        for index_pass in ((True,) if opts.get("index_only") else (False, True)):
            bpy.ops.wm.read_factory_settings(use_empty=True)  # no state survives from the previous render
            build_scene(bpy, spec, base_dir)
            scene = bpy.context.scene
            configure_render(bpy, scene, opts, index_pass=index_pass)
            scene.render.filepath = os.path.join(tmp, "index.exr" if index_pass else "beauty.exr")
            bpy.ops.render.render(write_still=False)
            # Blender 5.0 writes pixelAspectRatio differently into each part of a multilayer EXR and then
            # refuses the file; the pixels are rendered with the aspect already, so save with square pixels.
            scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
            bpy.data.images["Render Result"].save_render(scene.render.filepath, scene=scene)
            passes = read_exr_passes(scene.render.filepath)
            if index_pass:
                results["index"] = np.rint(passes["Object Index"][:, :, 0]).astype(np.float32)
            else:
                results["rgba"] = passes["Combined"]
                results["catcher"] = passes["Shadow Catcher"][:, :, :3]
    tmp_out = out_path + ".part.npz"
    np.savez(tmp_out, **results)  # type: ignore[arg-type]  # array names only (the stub fears a key named allow_pickle)
    os.replace(tmp_out, out_path)


def main() -> int:
    replies = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # Blender's C-level log lines go to stderr, never into the reply stream
    import bpy

    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        try:
            req = json.loads(line)
            cmd = req.get("cmd")
            if cmd == "quit":
                break
            if cmd == "ping":
                reply = {"ok": True, "blender": bpy.app.version_string, "protocol": PROTOCOL_VERSION}
            elif cmd == "render":
                t0 = time.perf_counter()
                render_frame(bpy, req["scene"], req["out"])
                reply = {"ok": True, "seconds": time.perf_counter() - t0}
            else:
                reply = {"ok": False, "error": f"unknown command {cmd!r}"}
        except Exception as exc:  # noqa: BLE001 - a bad frame must not kill the worker: report it and go on
            traceback.print_exc(file=sys.stderr)
            reply = {"ok": False, "error": f"{exc.__class__.__name__}: {exc}".replace("\n", " ")}
        replies.write(json.dumps(reply) + "\n")
        replies.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
