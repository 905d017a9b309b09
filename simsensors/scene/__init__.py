"""Pure scene data: cameras, objects, materials, lights, the study artefacts, and their loading from TOML."""
from .camera import Distortion, Intrinsics
from .errors import SceneError
from .loading import list_scenes, load_scene, scene_from_dict, scene_from_toml, scenes_dir
from .materials import Appearance, Material, get_material, list_materials, material_index, register_material
from .objects import Board, Box, Mesh, Primitive, SceneObject, Sphere, object_kinds, register_kind
from .scene import CameraPose, Light, Scene
from . import artefacts  # noqa: E402,F401  (registers the composite artefact kinds)

__all__ = ["Distortion", "Intrinsics", "SceneError", "list_scenes", "load_scene", "scene_from_dict",
           "scene_from_toml", "scenes_dir", "Appearance", "Material", "get_material", "list_materials",
           "material_index", "register_material", "Board", "Box", "Mesh", "Primitive", "SceneObject", "Sphere",
           "object_kinds", "register_kind", "CameraPose", "Light", "Scene"]
