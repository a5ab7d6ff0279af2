"""Synthetic depalletizing captures with exact ground truth (``depal synth``).

Modules, one job each: ``meshes`` (triangle primitives), ``textures`` (procedural albedo and
patch fields), ``items`` (category geometry), ``layouts`` (layout model, YAML files, mixes,
random sampling), ``assemble`` (layout -> world meshes + camera), ``render`` (Open3D ray
casting), ``sensor`` (sensor profiles and measurement effects), ``truth`` (ground truth,
occlusion, tight packs), ``preview`` (preview image), ``source`` (the ``scene_source`` plugin).

Frames: the *pallet frame* has its origin on the floor below the pallet centre, +z up, +x along
the pallet's 1.2 m side. The camera frame is OpenCV's (x right, y down, z forward). Metres.
"""
