"""RGB frames to H.264 access units (Annex B) for WebCodecs, and back for tests and benchmarks.

libx264 through PyAV with the ultrafast preset and zerolatency tuning (no B-frames, no
lookahead: one packet out per frame in), or NVENC where the machine has it. SPS and PPS
are repeated before every IDR picture, which WebCodecs needs to start decoding at any key
frame without a `description`. Key frames come when a client joins or asks, and when the
stream starts; never on a timer that nobody asked for.
"""

from __future__ import annotations

from fractions import Fraction

import av
import cv2
import numpy as np

PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium")


def _available(name: str) -> bool:
    try:
        av.codec.Codec(name, "w")
        return True
    except Exception:  # PyAV raises its own error types, differing between versions
        return False


# The stream says how its colours were made (cv2's RGB2YUV_I420 is BT.601, limited range, of sRGB pixels):
# without it a browser guesses BT.709 and greens come out 15% dark.
VUI = "colorprim=bt709:transfer=iec61966-2-1:colormatrix=smpte170m:range=tv"


class H264Encoder:
    def __init__(self, width: int, height: int, fps: float = 30.0, preset: str = "ultrafast", crf: int = 23,
                 codec: str = "auto"):
        if preset not in PRESETS:
            raise ValueError(f"preset {preset!r}: expected one of {', '.join(PRESETS)}")
        self.width, self.height = width + width % 2, height + height % 2  # 4:2:0 needs even sizes
        name = codec
        if codec == "auto":
            name = "h264_nvenc" if _available("h264_nvenc") and _nvenc_works(self.width, self.height) else "libx264"
        self.name = name
        self.ctx = av.CodecContext.create(name, "w")
        self.ctx.width, self.ctx.height = self.width, self.height
        self.ctx.pix_fmt = "yuv420p"
        self.ctx.time_base = Fraction(1, 1000)
        self.ctx.framerate = Fraction(round(fps * 1000), 1000)
        # The same colour signalling as VUI, through FFmpeg's fields, which NVENC writes into its VUI too
        # (it has no x264-params): ISO/IEC 23091-2 codes for BT.709 primaries, sRGB transfer, BT.601 matrix.
        self.ctx.color_primaries, self.ctx.color_trc, self.ctx.colorspace, self.ctx.color_range = 1, 13, 6, 1
        if name == "libx264":
            self.ctx.options = {"preset": preset, "tune": "zerolatency", "crf": str(crf),
                                "x264-params": "repeat-headers=1:keyint=100000:min-keyint=100000:scenecut=0:" + VUI}
        else:
            self.ctx.options = {"preset": "p1", "tune": "ull", "zerolatency": "1", "forced-idr": "1", "g": "100000"}
        self.frames = 0
        self.codec_string = ""

    def encode(self, rgb: np.ndarray, key: bool = False) -> tuple[bytes, bool]:
        """One RGB8 frame [h, w, 3] -> (Annex B access unit, is key frame)."""
        h, w = rgb.shape[:2]
        if (h, w) != (self.height, self.width):
            rgb = np.pad(rgb, ((0, self.height - h), (0, self.width - w), (0, 0)), mode="edge")
        i420 = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_I420)
        frame = av.VideoFrame.from_ndarray(i420, format="yuv420p")
        frame.pts = self.frames
        if key or self.frames == 0:
            frame.pict_type = av.video.frame.PictureType.I
        self.frames += 1
        packets = self.ctx.encode(frame)
        data = b"".join(bytes(p) for p in packets)
        is_key = any(p.is_keyframe for p in packets)
        if is_key and not self.codec_string:
            self.codec_string = avc_codec_string(data)
        return data, is_key

    def close(self) -> None:
        self.ctx.encode(None)  # flush: with zerolatency nothing is held back, but the codec is told to end


def _nvenc_works(w: int, h: int) -> bool:
    """NVENC is compiled into FFmpeg builds whether or not there is a GPU: try to open it."""
    try:
        ctx = av.CodecContext.create("h264_nvenc", "w")
        ctx.width, ctx.height, ctx.pix_fmt, ctx.time_base = w, h, "yuv420p", Fraction(1, 1000)
        ctx.open()
        return True
    except Exception:
        return False


def nal_units(data: bytes) -> list[bytes]:
    """The NAL units of an Annex B byte stream (start codes removed)."""
    out, i, n = [], 0, len(data)
    starts = []
    while True:
        j = data.find(b"\x00\x00\x01", i)
        if j < 0:
            break
        starts.append(j + 3)
        i = j + 3
    for k, s in enumerate(starts):
        end = starts[k + 1] - 3 if k + 1 < len(starts) else n
        out.append(data[s:end].rstrip(b"\x00") if k + 1 < len(starts) else data[s:end])
    return out


def avc_codec_string(data: bytes) -> str:
    """WebCodecs' codec string ("avc1.PPCCLL") from the SPS of a key frame."""
    for nal in nal_units(data):
        if nal and nal[0] & 0x1F == 7 and len(nal) >= 4:
            return f"avc1.{nal[1]:02X}{nal[2]:02X}{nal[3]:02X}"
    raise ValueError("no SPS in this access unit")


class H264Decoder:
    """For tests and benchmarks: access units back to RGB."""

    def __init__(self):
        self.ctx = av.CodecContext.create("h264", "r")

    def decode(self, data: bytes) -> list[np.ndarray]:
        return [rgb for rgb, _ in self.decode_with_luma(data)]

    def decode_with_luma(self, data: bytes) -> list[tuple[np.ndarray, np.ndarray]]:
        """RGB, and the luma plane as decoded (what a browser's VideoFrame.copyTo gives)."""
        frames = self.ctx.decode(av.Packet(data))
        return [(f.to_ndarray(format="rgb24"), f.to_ndarray(format="yuv420p")[: f.height]) for f in frames]
