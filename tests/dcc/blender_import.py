"""Run by Blender's Python (the ``bpy`` wheel): import a USD stage with the importer's default
options and print, as one JSON line prefixed ``RESULT``, each mesh's materials and each
material's Principled BSDF inputs. Imports nothing of brdf_usd (Blender has its own USD)."""

import json
import sys

import bpy

bpy.ops.wm.read_factory_settings(use_empty=True)
assert bpy.ops.wm.usd_import(filepath=sys.argv[-1]) == {"FINISHED"}
meshes = {ob.name: [s.material.name if s.material else None for s in ob.material_slots]
          for ob in bpy.data.objects if ob.type == "MESH"}
materials = {}
for m in bpy.data.materials:
    nodes = [n for n in m.node_tree.nodes if n.type == "BSDF_PRINCIPLED"] if m.node_tree else []
    if nodes:
        bsdf = nodes[0].inputs
        materials[m.name] = {"base_color": list(bsdf["Base Color"].default_value)[:3],
                             "metallic": bsdf["Metallic"].default_value,
                             "roughness": bsdf["Roughness"].default_value}
print("RESULT " + json.dumps({"blender": bpy.app.version_string, "meshes": meshes,
                              "materials": materials}))
