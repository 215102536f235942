"""Decoding ``sensor_msgs/Image`` and ``CompressedImage`` into RGB (§9.6).

Raw encodings (the names of ``sensor_msgs/image_encodings``, case-insensitive):

* ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``8UC3`` (taken as RGB);
* ``rgb16``, ``bgr16``, ``rgba16``, ``bgra16`` (scaled to 8 bits);
* grey: ``mono8``, ``8UC1``, ``mono16``, ``16UC1`` (repeated over the three channels);
* packed YUV 4:2:2 from USB cameras: ``yuv422`` / ``uyvy`` / ``yuv422_uyvy`` (byte order
  U Y V Y) and ``yuyv`` / ``yuv422_yuy2`` (Y U Y V), converted with OpenCV;
* Bayer mosaics ``bayer_rggb8``, ``bayer_bggr8``, ``bayer_gbrg8``, ``bayer_grbg8`` (and the
  ``16`` variants), demosaiced with OpenCV (the codes ``cv_bridge`` uses).

Compressed images: anything ``cv2.imdecode`` reads (JPEG, PNG).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from perception.bags.poses import norm_type

__all__ = ["GREY_ENCODINGS", "IMAGE_TYPES", "SUPPORTED_ENCODINGS", "image_from_msg"]

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")

_CHANNELS8 = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "8uc3": 3, "mono8": 1, "8uc1": 1}
_CHANNELS16 = {"rgb16": 3, "bgr16": 3, "rgba16": 4, "bgra16": 4, "mono16": 1, "16uc1": 1}
_YUV = {"yuv422": "UYVY", "uyvy": "UYVY", "yuv422_uyvy": "UYVY", "yuyv": "YUYV"}
_YUV["yuv422_yuy2"] = "YUYV"
_BAYER = {"rggb": "BayerBG", "bggr": "BayerRG", "gbrg": "BayerGR", "grbg": "BayerGB"}
GREY_ENCODINGS = ("mono8", "8uc1", "mono16", "16uc1")
SUPPORTED_ENCODINGS = tuple(
    list(_CHANNELS8)
    + list(_CHANNELS16)
    + list(_YUV)
    + [f"bayer_{p}{b}" for p in _BAYER for b in ("8", "16")]
)


def _rows(raw: np.ndarray, h: int, step: int, row_bytes: int, enc: str, w: int) -> np.ndarray:
    if step < row_bytes or raw.size < h * step:
        raise ValueError(
            f"image data too short for {w}x{h} {enc} ({raw.size} bytes, step {step}, "
            f"need {h} rows of {row_bytes})"
        )
    return raw[: h * step].reshape(h, step)[:, :row_bytes]


def _to8(img16: np.ndarray) -> np.ndarray:
    return (img16.astype(np.float64) / 257.0 + 0.5).astype(np.uint8)


def image_from_msg(msg: Any, msgtype: str) -> np.ndarray:
    """Decode an image message into ``[h, w, 3]`` uint8 RGB.

    Args:
        msg: A deserialised ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``.
        msgtype: Its type name.

    Returns:
        The RGB image (grey images are repeated over the three channels; 16-bit images are
        scaled to 8 bits).

    Raises:
        ValueError: On an unsupported encoding, data too short for the size, or an
            undecodable compressed image.
    """
    import cv2

    t = norm_type(msgtype)
    if t == "sensor_msgs/msg/CompressedImage":
        buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
        if bgr is None:
            raise ValueError(f"cannot decode compressed image (format {msg.format!r})")
        return np.ascontiguousarray(bgr[..., ::-1])
    if t != "sensor_msgs/msg/Image":
        raise ValueError(f"not an image message type: {msgtype}")
    enc = str(msg.encoding).lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if enc in _CHANNELS8:
        c = _CHANNELS8[enc]
        img = _rows(raw, h, step, w * c, enc, w).reshape(h, w, c)
    elif enc in _CHANNELS16:
        c = _CHANNELS16[enc]
        dt = ">u2" if int(msg.is_bigendian) else "<u2"
        rows = _rows(raw, h, step, 2 * w * c, enc, w).copy()
        img = _to8(rows.view(dt).reshape(h, w, c))
    elif enc in _YUV:
        packed = np.ascontiguousarray(_rows(raw, h, step, 2 * w, enc, w).reshape(h, w, 2))
        code = getattr(cv2, f"COLOR_YUV2RGB_{_YUV[enc]}")
        return cv2.cvtColor(packed, code)
    elif enc.startswith("bayer_") and enc[6:10] in _BAYER and enc[10:] in ("8", "16"):
        code = getattr(cv2, f"COLOR_{_BAYER[enc[6:10]]}2RGB")
        if enc.endswith("16"):
            dt = ">u2" if int(msg.is_bigendian) else "<u2"
            mosaic = _to8(_rows(raw, h, step, 2 * w, enc, w).copy().view(dt).reshape(h, w))
        else:
            mosaic = np.ascontiguousarray(_rows(raw, h, step, w, enc, w))
        return cv2.cvtColor(mosaic, code)
    else:
        raise ValueError(
            f"unsupported image encoding {msg.encoding!r} (supported: "
            f"{', '.join(SUPPORTED_ENCODINGS)}, or a CompressedImage)"
        )
    if c == 1:
        return np.repeat(img, 3, axis=2)
    if enc.startswith("bgr"):
        img = img[..., [2, 1, 0]]
    return np.ascontiguousarray(img[..., :3])
