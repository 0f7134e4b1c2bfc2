"""Depth images of a bag to (H, W) float32 metres: raw `sensor_msgs/Image` and
`sensor_msgs/CompressedImage` in image_transport's `compressedDepth` format.

Raw images: 16UC1 / mono16 in millimetres, 32FC1 in metres.

compressedDepth (compressed_depth_image_transport), format `"<encoding>; compressedDepth"`
(newer publishers add ` png`): the data is a 12-byte ConfigHeader (int32 compression format,
two float32 `depthParam`, little-endian) followed by a 16-bit grayscale PNG.

- `16UC1; compressedDepth`: the PNG holds the depth in millimetres; depthParam is unused.
- `32FC1; compressedDepth`: the PNG holds quantised inverse depth q, written as
  q = A / depth + B for depth below the publisher's depth_max and 0 otherwise, with
  A = depthParam[0] and B = depthParam[1]; it is read back as depth = A / (q - B), 0 = no return.

The RVL variant (`compressedDepth rvl`) and colour formats (jpeg, png of rgb8 / bgr8) are not
depth we can read: BagError naming the topic and the format. PNG decoding is Pillow's.
"""

from __future__ import annotations

import io
import struct
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools.errors import BagError

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
DEPTH_ENCODINGS = {"16UC1": ("<u2", 0.001), "mono16": ("<u2", 0.001), "32FC1": ("<f4", 1.0)}
"""Raw Image encoding -> (numpy dtype, metres per unit)."""
COMPRESSED_DEPTH = "compressedDepth"
_CONFIG_HEADER = struct.Struct("<iff")
"""compressed_depth_image_transport's ConfigHeader: format enum, depthParam[2]."""


def decode_depth(msg: Any, *, where: str) -> NDArray[np.float32]:
    """(H, W) float32 metres of a ROS 2 form Image or CompressedImage; 0 = no return.

    BagError naming `where` (bag and topic) for an encoding or format that is not depth.
    """
    if hasattr(msg, "format"):  # CompressedImage: Image has `encoding` instead
        out = _decode_compressed(msg, where=where)
    else:
        out = _decode_raw(msg, where=where)
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)


def _decode_raw(msg: Any, *, where: str) -> NDArray[np.float32]:
    enc = DEPTH_ENCODINGS.get(msg.encoding)
    if enc is None:
        raise BagError(f"{where}: unsupported depth image encoding '{msg.encoding}' "
                       "(16UC1 millimetres or 32FC1 metres)")
    dtype, scale = enc
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    data = np.asarray(msg.data, dtype=np.uint8)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if step < w * dt.itemsize or len(data) < h * step:
        raise BagError(f"{where}: depth image {w}x{h} step {step} has {len(data)} bytes")
    px = data[: h * step].reshape(h, step)[:, : w * dt.itemsize].copy().view(dt)
    return px.astype(np.float32) * np.float32(scale)


def _decode_compressed(msg: Any, *, where: str) -> NDArray[np.float32]:
    fmt = str(msg.format)
    encoding, _, method = (part.strip() for part in fmt.partition(";"))
    words = method.split()
    if not words or words[0] != COMPRESSED_DEPTH or words[1:] not in ([], ["png"]) or \
            encoding not in ("16UC1", "32FC1"):
        raise BagError(f"{where}: CompressedImage format '{fmt}' is not depth this importer "
                       "reads (16UC1 or 32FC1 '; compressedDepth' PNG; colour jpeg / png and "
                       "'compressedDepth rvl' are not)")
    data = bytes(np.asarray(msg.data, dtype=np.uint8))
    if len(data) <= _CONFIG_HEADER.size:
        raise BagError(f"{where}: compressedDepth image has {len(data)} bytes, no PNG after "
                       "its 12-byte header")
    _, quant_a, quant_b = _CONFIG_HEADER.unpack_from(data)
    px = _png16(data[_CONFIG_HEADER.size:], where=where)
    if encoding == "16UC1":
        return px.astype(np.float32) * np.float32(0.001)
    q = px.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.float32(quant_a) / (q - np.float32(quant_b))
    return np.where(px > 0, depth, np.float32(0.0)).astype(np.float32)


def _png16(png: bytes, *, where: str) -> NDArray[np.uint16]:
    """(H, W) uint16 pixels of a 16-bit grayscale PNG."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(png)) as img:
            if img.format != "PNG" or img.mode not in ("I;16", "I;16B", "I"):
                raise BagError(f"{where}: compressedDepth payload is a {img.format} "
                               f"{img.mode} image, expected a 16-bit grayscale PNG")
            px = np.asarray(img)
    except (UnidentifiedImageError, OSError, ValueError) as err:
        raise BagError(f"{where}: compressedDepth payload is not a readable PNG "
                       f"({type(err).__name__}: {err})") from err
    if px.ndim != 2:
        raise BagError(f"{where}: compressedDepth PNG has shape {px.shape}, expected (H, W)")
    return px.astype(np.uint16)


__all__ = ["COMPRESSED_TYPE", "DEPTH_ENCODINGS", "IMAGE_TYPE", "decode_depth"]
