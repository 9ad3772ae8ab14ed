"""Texture discovery: the explicit image, the material's, or one found beside the file.

Also the per-format v flip of the UVs (see :mod:`autofdp.io.mesh` on the UV convention).
"""

from __future__ import annotations

import fnmatch
import logging
from pathlib import Path

import numpy as np
from PIL import Image

from autofdp.errors import MeshError
from autofdp.io.formats import RawGeometry

logger = logging.getLogger(__name__)


_IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")


_TEXTURE_NAME_PATTERNS = ("color", "*diffuse*", "*albedo*", "*col*")


def resolve_texture(
    path: Path, explicit: str | Path | None, geom: RawGeometry
) -> tuple[np.ndarray | None, str]:
    """Texture ``(h, w, 3) uint8`` and its source: explicit, material, beside the file."""
    if geom.uv_table is None:
        if explicit is not None:
            logger.warning(
                "%s: has no texture coordinates; the texture %s is ignored", path, explicit
            )
        return None, ""
    if explicit is not None:
        return image_array(
            open_image(Path(explicit).expanduser(), path, explicit=True)
        ), "explicit"
    if geom.material_image is not None:
        return image_array(geom.material_image), "material"
    beside = texture_beside(path)
    if beside is not None:
        image = open_image(beside, path, explicit=False)
        if image is not None:
            logger.info("%s: using texture %s found beside it", path, beside.name)
            return image_array(image), "beside"
    return None, ""


def texture_beside(path: Path) -> Path | None:
    """Same-stem image, else the only image named like a colour map, in the mesh's folder."""
    images = sorted(
        p for p in path.parent.iterdir() if p.is_file() and p.suffix.lower() in _IMAGE_EXTENSIONS
    )
    for image in images:
        if image.stem == path.stem:
            return image
    named = [
        p
        for p in images
        if any(fnmatch.fnmatchcase(p.stem.lower(), pattern) for pattern in _TEXTURE_NAME_PATTERNS)
    ]
    if len(named) == 1:
        return named[0]
    if len(named) > 1:
        logger.warning(
            "%s: several possible textures beside it (%s); pass --texture to choose one",
            path,
            ", ".join(p.name for p in named),
        )
    return None


def open_image(image_path: Path, mesh_path: Path, *, explicit: bool) -> Image.Image | None:
    """Open an image; a bad explicit texture is an error, a bad discovered one a warning."""
    try:
        image = Image.open(image_path)
        image.load()
        return image
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
        if explicit:
            raise MeshError(
                f"{image_path}: texture for {mesh_path.name} cannot be read ({exc}); give a "
                "PNG or JPEG image"
            ) from exc
        logger.warning("%s: texture %s cannot be read (%s); ignored", mesh_path, image_path, exc)
        return None


def image_array(image: Image.Image) -> np.ndarray:
    """``(h, w, 3) uint8`` RGB of any PIL image (alpha dropped, palette expanded)."""
    return np.array(image.convert("RGB"), dtype=np.uint8)


def oriented_uv(
    geom: RawGeometry, source: str, flip_v: bool | None, path: Path
) -> np.ndarray | None:
    """UV table in the OBJ convention, after the per-format or explicit v flip."""
    if geom.uv_table is None:
        return None
    if flip_v is None:
        # a glTF that embeds its image is self-consistent; one whose image comes from elsewhere
        # was paired with it by an OBJ-style sampler (three.js TextureLoader flipY = true)
        flip_v = geom.gltf and source in ("beside", "explicit")
        if flip_v:
            logger.info(
                "%s: glTF texture is not embedded; reading its UVs in the OBJ convention "
                "(pass flip_v=False if the texture lands upside down)",
                path,
            )
    uv = geom.uv_table.copy()
    if flip_v:
        uv[:, 1] = 1.0 - uv[:, 1]
    return uv
