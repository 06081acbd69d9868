"""Codecs of both wire protocols: round trips, and malformed input always a ProtocolError."""

import json
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from instantxr.encoder import protocol as p
from instantxr.encoder.scheduler import Scheduler, SchedulerConfig, View
from instantxr.renderer.camera import Intrinsics, gl_projection, look_at


def request(**kw) -> p.FrameRequest:
    base = dict(index=7, eye=1, tile=(0, 0, 64, 32), width=128, height=64, intrinsics=(60.0, 60.0, 64.0, 32.0),
                c2w=look_at((1.0, 1.6, 2.0), (0.0, 1.0, 0.0)), scene_time=1.25, budget_ms=33.0, pose_seq=99)
    return p.FrameRequest(**{**base, **kw})


def test_request_round_trip():
    r = request()
    back = p.decode_request(p.encode_request(r))
    assert (back.index, back.eye, back.tile, back.width, back.height, back.pose_seq) == (7, 1, (0, 0, 64, 32),
                                                                                         128, 64, 99)
    np.testing.assert_array_equal(back.c2w, r.c2w)
    assert back.intrinsics == r.intrinsics and back.scene_time == 1.25 and back.budget_ms == 33.0


@pytest.mark.parametrize("bad, reason", [
    (dict(tile=(60, 0, 100, 32)), "not inside"), (dict(width=0), "image size"), (dict(width=10**6), "image size"),
    (dict(intrinsics=(math.nan, 1.0, 1.0, 1.0)), "intrinsics"), (dict(c2w=np.diag([1.0, 2.0, 1.0, 1.0])), "rigid"),
    (dict(c2w=np.full((4, 4), np.inf)), "NaN or inf"), (dict(budget_ms=0.0), "budget"), (dict(eye=2), "eye 2")])
def test_bad_requests(bad, reason):
    with pytest.raises(p.ProtocolError, match=reason):
        p.decode_request(p.encode_request(request(**bad)))


def test_wrong_version_and_truncation():
    data = bytearray(p.encode_request(request()))
    data[4] = 9
    with pytest.raises(p.ProtocolError, match="version 9"):
        p.decode_request(bytes(data))
    with pytest.raises(p.ProtocolError, match="version 9"):  # an older peer's shorter message: told why
        p.decode_request(bytes(data[:-20]))
    with pytest.raises(p.ProtocolError, match="truncated"):
        p.decode_request(p.encode_request(request())[:-1])
    with pytest.raises(p.ProtocolError, match="bytes, expected"):
        p.decode_request(p.encode_request(request()) + b"\0")


def test_response_round_trip_and_size_checks():
    rgb = np.arange(64 * 32 * 3, dtype=np.uint8).tobytes()
    depth = np.full(64 * 32, 2.5, np.float16).tobytes()
    r = p.FrameResponse(7, 1, (0, 0, 64, 32), p.OK, rgb, depth, 1.0, 2.0, 30.0, 99)
    back = p.decode_response(p.encode_response(r))
    assert back.image().shape == (32, 64, 3) and float(back.depth_m()[5, 5]) == 2.5 and back.pose_seq == 99
    with pytest.raises(p.ProtocolError, match="header says"):
        p.decode_response(p.encode_response(r)[:-10])
    short = p.FrameResponse(7, 1, (0, 0, 64, 32), p.OK, rgb[:-3], depth + b"\0\0\0")
    with pytest.raises(p.ProtocolError, match="carries"):
        p.decode_response(p.encode_response(short))
    err = p.decode_response(p.encode_response(p.FrameResponse(7, 0, (0, 0, 1, 1), p.ERROR, b"scene not loaded")))
    assert err.error == "scene not loaded"


@pytest.mark.parametrize("bad, reason", [
    (dict(gl_ms=math.nan), "not 0.."), (dict(nerf_ms=-1.0), "not 0.."), (dict(queue_ms=math.inf), "not 0.."),
    (dict(rays=64 * 32 + 1), "rays")])
def test_a_renderer_cannot_report_impossible_times_or_rays(bad, reason):
    """Times and ray counts steer the scheduler and dynamic resolution: a NaN would freeze the stride."""
    rgb, depth = bytes(64 * 32 * 3), bytes(64 * 32 * 2)
    r = p.FrameResponse(**{**dict(index=7, eye=1, tile=(0, 0, 64, 32), status=p.OK, rgb=rgb, depth=depth), **bad})
    with pytest.raises(p.ProtocolError, match=reason):
        p.decode_response(p.encode_response(r))


@given(st.binary(max_size=600))
def test_random_bytes_never_escape_as_anything_but_protocol_errors(data):
    for decode in (p.decode_request, p.decode_response, p.decode_client, p.decode_video):
        try:
            decode(data)
        except p.ProtocolError:
            pass


def col(m) -> list:
    return np.asarray(m).T.reshape(-1).tolist()


def test_client_messages():
    k = Intrinsics(500.0, 500.0, 640.0, 640.0, 1280, 1280)
    proj = gl_projection(k, 0.1, 100.0)
    hello = p.decode_client(json.dumps({"type": "hello", "version": 1, "token": "t",
                                        "eyes": [{"viewport": [0, 0, 1280, 1280], "projection": col(proj)}]}))
    assert isinstance(hello, p.Hello)
    np.testing.assert_allclose(p.intrinsics_from_projection(hello.eyes[0].projection, 1280, 1280),
                               (500.0, 500.0, 640.0, 640.0))
    left, right = look_at((-0.032, 1.6, 0.0), (-0.032, 1.6, -1.0)), look_at((0.032, 1.6, 0.0), (0.032, 1.6, -1.0))
    pose = p.decode_client(json.dumps({"type": "pose", "seq": 3, "t": 1234.5, "eyes": [col(left), col(right)]}))
    np.testing.assert_allclose(pose.eyes[1], right)
    assert isinstance(p.decode_client('{"type": "keyframe"}'), p.KeyframeRequest)
    mv = p.decode_client('{"type": "move", "asset": "duck", "translation": [1, 0, 2], "scale": 0.5}')
    assert mv.translation == (1.0, 0.0, 2.0) and mv.rotation is None and mv.scale == 0.5


@pytest.mark.parametrize("msg, reason", [
    ("not json", "not JSON"), ("[1, 2]", "object"), ('{"type": "dance"}', "unknown message type"),
    ('{"type": "pose", "seq": -1, "t": 0, "eyes": []}', "seq"),
    ('{"type": "pose", "seq": 1, "t": 0, "eyes": [[1, 2, 3]]}', "16 numbers"),
    ('{"type": "pose", "seq": 1, "t": 0, "eyes": [[2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]]}', "rigid"),
    ('{"type": "pose", "seq": 1, "t": NaN, "eyes": [[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]]}', "NaN"),
    ('{"type": "hello", "version": 2, "token": "t", "eyes": []}', "version 2"),
    ('{"type": "hello", "version": 1, "token": 5, "eyes": []}', "token"),
    ('{"type": "move", "asset": "a", "scale": -1}', "positive"),
    ("[" * 100000, "limit"),
])
def test_bad_client_messages(msg, reason):
    with pytest.raises(p.ProtocolError, match=reason):
        p.decode_client(msg)


def test_video_packet_round_trip():
    data = p.encode_video(41, True, 7, 1234.5, b"\0\0\0\1\x67abc")
    assert p.decode_video(data) == (41, True, 7, 1234.5, b"\0\0\0\1\x67abc", False)
    assert p.decode_video(p.encode_video(3, False, 9, 0.5, b"x", own=True)) == (3, False, 9, 0.5, b"x", True)
    with pytest.raises(p.ProtocolError):
        p.decode_video(data[:-1])


def test_the_encoder_never_imports_torch():
    import subprocess
    import sys

    code = ("import sys, instantxr.encoder.server, instantxr.encoder.up, instantxr.encoder.video; "
            "sys.exit('torch' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# -- structure-aware fuzzing: valid framing, mutated fields, so the checks past the first are reached ------

_u32, _f64 = st.integers(0, 2**32 - 1), st.floats(allow_nan=True, allow_infinity=True, width=64)
_REQ_FIELDS = [  # (format character of protocol._REQ after the header, strategy)
    *[("Q", st.integers(0, 2**64 - 1))] * 2, *[("B", st.integers(0, 255))] * 2, *[("I", _u32)] * 6,
    *[("d", _f64)] * 22, *[("f", st.floats(allow_nan=True, allow_infinity=True, width=32))] * 4]


@settings(max_examples=400, deadline=None)
@given(st.data())
def test_a_request_with_any_field_mutated_decodes_or_is_refused(data):
    """A valid request with one field of its packed layout replaced by any value of that field's type: the
    decoder returns a request within the documented bounds or raises ProtocolError, nothing else."""
    fields = list(p._REQ.unpack(p.encode_request(request())))
    i = data.draw(st.integers(3, len(fields) - 1), label="field")  # past magic, version, reserved
    fields[i] = data.draw(_REQ_FIELDS[i - 3][1], label="value")
    try:
        r = p.decode_request(p._REQ.pack(*fields))
    except p.ProtocolError:
        return
    x, y, w, h = r.tile
    assert 0 < r.width <= p.MAX_SIDE and 0 < r.height <= p.MAX_SIDE and x + w <= r.width and y + h <= r.height
    assert np.isfinite(r.c2w).all() and r.budget_ms > 0 and all(math.isfinite(v) for v in r.intrinsics)
    assert all(math.isfinite(v) for v in r.fovea) and 1 <= r.fovea[3] <= p.MAX_STRIDE and r.fovea[2] >= 0


@settings(max_examples=400, deadline=None)
@given(status=st.integers(0, 2**16 - 1), tile=st.tuples(_u32, _u32, st.integers(0, 64), st.integers(0, 64)),
       n_rgb=st.integers(0, 64 * 64 * 3 + 8), n_depth=st.integers(0, 64 * 64 * 2 + 8), eye=st.integers(0, 255),
       index=st.integers(0, 8), extra=st.integers(-8, 8))
def test_a_response_with_mutated_fields_never_breaks_the_scheduler(status, tile, n_rgb, n_depth, eye, index, extra):
    """A response header with its tile, lengths, status and eye mutated (and a body of about the size it says)
    is refused, or it reaches the scheduler, which takes it or ignores it but never raises."""
    head = struct.pack("<4sHHQQB3x4I3fIII", b"IXRF", p.RENDERER_VERSION, status, index, 0, eye, *tile, 1.0, 2.0, 3.0,
                       0, n_rgb, n_depth)
    body = bytes(max(0, n_rgb + n_depth + (extra if extra < 0 or n_rgb == 0 else 0)))
    try:
        r = p.decode_response(head + body)
    except p.ProtocolError:
        return
    s = Scheduler(SchedulerConfig(), [View(64, 32, (50.0, 50.0, 32.0, 16.0))] * 2)
    s.add_renderer("r")
    s.issue(0.0, [np.eye(4)] * 2)
    s.complete("r", r, 0.01)
    s.expire(100.0)


_json_values = st.recursive(st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=8),
                            lambda c: st.lists(c, max_size=20) | st.dictionaries(st.text(max_size=8), c, max_size=4),
                            max_leaves=40)


def _valid_client_messages():
    proj = np.asarray(gl_projection(Intrinsics(80.0, 80.0, 80.0, 60.0, 160, 120), 0.1, 100.0)).T.reshape(-1).tolist()
    eye = np.eye(4).reshape(-1).tolist()
    return [{"type": "hello", "version": 1, "token": "t", "stats": False,
             "eyes": [{"viewport": [0, 0, 160, 120], "projection": proj}] * 2},
            {"type": "pose", "seq": 3, "t": 1.5, "eyes": [eye, eye]},
            {"type": "move", "asset": "cube", "translation": [0, 1, 0], "rotation": [0, 0, 0, 1], "scale": 0.5}]


def _paths(v, prefix=()):
    yield prefix
    if isinstance(v, dict):
        for k, x in v.items():
            yield from _paths(x, (*prefix, k))
    elif isinstance(v, list):
        for i, x in enumerate(v[:3]):
            yield from _paths(x, (*prefix, i))


@settings(max_examples=600, deadline=None)
@given(st.data())
def test_valid_client_json_with_any_value_mutated_decodes_or_is_refused(data):
    """Valid hello, pose and move messages with one value anywhere in them replaced by any JSON value: a
    ProtocolError or a message whose fields have the documented types and bounds."""
    msg = data.draw(st.sampled_from(_valid_client_messages()))
    path = data.draw(st.sampled_from([q for q in _paths(msg) if q]), label="path")
    target = msg
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = data.draw(_json_values, label="value")
    try:
        text = json.dumps(msg)
    except ValueError:
        return
    try:
        m = p.decode_client(text)
    except p.ProtocolError:
        return
    if isinstance(m, p.Hello):
        assert 1 <= len(m.eyes) <= 2 and all(1 <= min(e.viewport[2:]) and max(e.viewport[2:]) <= p.MAX_SIDE
                                              for e in m.eyes)
        from instantxr.encoder.server import Session, SessionConfig

        Session(SessionConfig("t", "r", eye_width=64)).on_hello(m)  # shapes a stream without raising
    elif isinstance(m, p.Pose):
        assert all(np.isfinite(e).all() and e.shape == (4, 4) for e in m.eyes) and m.seq >= 0
