"""Render one frame of a clfluid VDB sequence in Blender (Cycles on the CPU), headless:

    blender -b --python tests/clients/blender_render.py -- VDB_DIR OUT.png [--frame N]
        [--samples 16] [--size 160x120] [--density 8]

VDB_DIR holds ``density_NNNN.vdb`` (``clfluid.io.formats.vdb``); they are imported as one
volume object with a sequence (``bpy.ops.object.volume_import``), turned from the
simulation's y-up to Blender's z-up (+90 degrees about x: the simulation's y is
Blender's z, its z is Blender's -y), shaded with a Principled Volume reading the grid
``density``, framed by a camera in front of it (Blender's -y side, looking at the
volume's bounding box), lit by a sun, and rendered to OUT.png. ``--frame`` picks the file
(its index NNNN; default: the last). Prints one line ``blender_render: {...}`` (JSON) with
what was rendered.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import bpy
from mathutils import Vector


def arguments():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="blender -b --python blender_render.py --")
    p.add_argument("vdb_dir", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--frame", type=int, default=None, help="the file density_NNNN.vdb to render (default: the last)")
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--size", default="160x120", help="WIDTHxHEIGHT in pixels")
    p.add_argument("--density", type=float, default=8.0, help="the Principled Volume's density multiplier")
    return p.parse_args(argv)


def import_sequence(vdb_dir: Path, frame):
    files = sorted(vdb_dir.glob("density_[0-9][0-9][0-9][0-9].vdb"))
    if not files:
        sys.exit(f"blender_render: {vdb_dir}: no density_NNNN.vdb files")
    indices = [int(f.stem.split("_")[1]) for f in files]
    if frame is None:
        frame = indices[-1]
    if frame not in indices:
        sys.exit(f"blender_render: --frame {frame}: {vdb_dir} has {indices[0]}..{indices[-1]}")
    bpy.ops.object.volume_import(filepath=str(files[0]), directory=str(vdb_dir) + "/",
                                 files=[{"name": f.name} for f in files], relative_path=False)
    obj = bpy.context.selected_objects[0]
    vol = obj.data
    # sequence frame 1 is the first file; files are consecutive in a clfluid run (checked)
    if indices != list(range(indices[0], indices[0] + len(indices))):
        sys.exit(f"blender_render: {vdb_dir}: the frame files are not consecutive ({indices[:5]}...)")
    vol.is_sequence = len(files) > 1
    vol.frame_start = 1
    vol.frame_duration = len(files)
    bpy.context.scene.frame_set(indices.index(frame) + 1)
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)     # simulation y-up -> Blender z-up
    bpy.context.view_layer.update()
    vol.grids.load()
    names = [g.name for g in vol.grids]
    if "density" not in names:
        sys.exit(f"blender_render: {files[0]}: no grid 'density' (has {names})")
    return obj, frame, files[indices.index(frame)], names


def shade(obj, density):
    mat = bpy.data.materials.new("smoke")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    for n in list(nodes):
        nodes.remove(n)
    out = nodes.new("ShaderNodeOutputMaterial")
    vol = nodes.new("ShaderNodeVolumePrincipled")
    vol.inputs["Color"].default_value = (0.9, 0.9, 0.9, 1.0)
    vol.inputs["Density"].default_value = density
    vol.inputs["Density Attribute"].default_value = "density"
    mat.node_tree.links.new(vol.outputs["Volume"], out.inputs["Volume"])
    obj.data.materials.append(mat)


def world_bounds(obj):
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    return lo, hi


def frame_camera(scene, lo, hi, width, height):
    centre = (lo + hi) / 2
    radius = max((hi - lo).length / 2, 1e-6)
    cam_data = bpy.data.cameras.new("camera")
    cam_data.lens_unit = "FOV"
    cam_data.angle = math.radians(40.0)
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    # the narrower of the two view angles must hold the bounding sphere
    half = math.atan(math.tan(cam_data.angle / 2) * min(width, height) / max(width, height))
    distance = radius / math.sin(half) * 1.05
    cam.location = centre + Vector((0.0, -distance, 0.0))
    cam.rotation_euler = (centre - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam_data.clip_end = distance + 4 * radius
    scene.camera = cam
    return cam


def light(scene):
    sun_data = bpy.data.lights.new("sun", type="SUN")
    sun_data.energy = 4.0
    sun = bpy.data.objects.new("sun", sun_data)
    sun.rotation_euler = (math.radians(50), math.radians(-30), math.radians(20))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.02, 0.03, 0.05, 1.0)
    scene.world = world


def render_settings(scene, out: Path, samples, width, height):
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False       # Debian's build has no OpenImageDenoise
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.volume_bounces = 0
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(out)


def main():
    args = arguments()
    width, height = (int(v) for v in args.size.lower().split("x"))
    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    obj, frame, path, grids = import_sequence(args.vdb_dir.resolve(), args.frame)
    shade(obj, args.density)
    lo, hi = world_bounds(obj)
    frame_camera(scene, lo, hi, width, height)
    light(scene)
    render_settings(scene, args.out.resolve(), args.samples, width, height)
    t1 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    t2 = time.perf_counter()
    print("blender_render: " + json.dumps({
        "file": str(path), "frame": frame, "grids": grids, "sequence_length": obj.data.frame_duration,
        "bounds_world": [list(lo), list(hi)], "out": str(args.out), "samples": args.samples,
        "size": [width, height], "setup_s": round(t1 - t0, 3), "render_s": round(t2 - t1, 3),
        "blender": bpy.app.version_string}))


main()
