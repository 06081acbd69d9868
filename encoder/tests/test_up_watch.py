"""What `instantxr up` says while a session runs: viewers joining and leaving, and the rate they get."""

from instantxr.encoder.up import Watch


def status(clients, joined, fps=0.0, renderers=2, p50=None):
    return {"clients": clients, "viewers_joined": joined, "renderers": renderers, "delivered_fps": fps,
            "latency_ms_p50": p50}


def test_viewers_joining_and_leaving_and_the_rate_every_few_seconds():
    now, said = [0.0], []
    w = Watch("http://127.0.0.1:1", "t", renderers=2, clock=lambda: now[0], say=said.append)
    w.look(status(0, 0))
    assert said == []  # nobody watching: nothing to say
    now[0] = 1.0
    w.look(status(1, 1))
    assert said == ["up: a viewer joined (1 watching)"]
    now[0] = 5.5
    w.look(status(1, 1, fps=9.8, p50=112.4))
    assert said[-1] == "up: 1 watching, 2/2 renderers, 9.8 fps delivered, 112 ms from pose to packet (median)"
    now[0] = 6.5
    w.look(status(2, 2, fps=9.9, renderers=1))
    assert said[-1] == "up: a viewer joined (2 watching)"  # the rate again only 5 s after the last
    now[0] = 11.0
    w.look(status(0, 2))
    assert said[-1] == "up: 2 viewers left (0 watching)" and len(said) == 4
    w.look(status(0, 3))  # one came and went between two looks
    assert said[-2:] == ["up: a viewer joined (0 watching)", "up: a viewer left (0 watching)"]


def test_an_encoder_that_does_not_answer_is_passed_over():
    said = []
    Watch("http://127.0.0.1:1", "t", renderers=1, say=said.append).look()  # nothing listens on port 1
    assert said == []
