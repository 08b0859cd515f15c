"""The simulated survey world and the vehicle's camera: terrain, locusts, frames, tiles.

See docs/world.md for what the world models, the tile label rule and the sources.
"""

from sitl.world.capture import (
    CAPTURES_FILE,
    CaptureRecord,
    read_captures,
    read_exif_gps,
    write_capture,
)
from sitl.world.errors import CaptureError, RenderError, WorldError
from sitl.world.locusts import (
    Insects,
    LocustPatch,
    PatchSpec,
    fao_band_size_class,
    fao_density_class,
    fao_swarm_size_class,
)
from sitl.world.payload import CameraPayload, CaptureFailure
from sitl.world.render import FrameGeometry, frame_geometry, render_frame
from sitl.world.tiles import MIN_VISIBLE_LENGTH_PX, TileSet, render_tiles
from sitl.world.world import World, generate_world, read_ground_truth

__all__ = [
    "CAPTURES_FILE",
    "MIN_VISIBLE_LENGTH_PX",
    "CameraPayload",
    "CaptureError",
    "CaptureFailure",
    "CaptureRecord",
    "FrameGeometry",
    "Insects",
    "LocustPatch",
    "PatchSpec",
    "RenderError",
    "TileSet",
    "World",
    "WorldError",
    "fao_band_size_class",
    "fao_density_class",
    "fao_swarm_size_class",
    "frame_geometry",
    "generate_world",
    "read_captures",
    "read_exif_gps",
    "read_ground_truth",
    "render_frame",
    "render_tiles",
    "write_capture",
]
