"""Writers on triggers (taifric.writers, taifric.triggers): where they act, that they change
no bit of a run, that one can stop it, and that checkpoints written by one resume bitwise."""
import numpy as np
import pytest

import taifric as tf
from taifric.checkpoint import Checkpointer, load_checkpoint
from taifric.triggers import EveryChunk, Periodic
from taifric.writers import CustomWriter, Writer


def _sim(**kw):  # 6000 steps of the default dt (2.5e-3 with pairs)
    scenes = tf.replicate(tf.Scene(particles=2, height=1.46, velocity=0.03), 3, perturb=0.05, seed=4)
    return tf.Simulation(scenes, tf.Protocol(t_end=15.0), record=("F",), record_every=0.25, collisions=True, **kw)


def _same(a, b):
    for k in tf.Result._ARRAYS:
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k
    assert np.array_equal(a.series["F"], b.series["F"])
    assert all(np.array_equal(x, y) for x, y in zip(a.events, b.events))


def test_periodic_accepts_its_steps_and_names_the_next_one():
    t = Periodic(1000, phase=250)
    assert [s for s in range(0, 3001) if t(s)] == [250, 1250, 2250]
    assert [t.next_step(s) for s in (0, 249, 250, 1249, 1250)] == [250, 250, 1250, 1250, 2250]
    assert Periodic(7).next_step(0) == 7 and Periodic(7)(0)
    assert EveryChunk()(12345) and EveryChunk().next_step(5) is None


@pytest.mark.parametrize("period, phase", [(0, 0), (2.5, 0), (-3, 0), (True, 0), (10, -1)])
def test_a_bad_trigger_is_refused_naming_its_parameter(period, phase):
    with pytest.raises(tf.ParameterError, match="period|phase"):
        Periodic(period, phase)


def test_writers_act_exactly_at_their_trigger_steps_and_change_no_bit():
    plain = _sim().run()
    sim = _sim(chunk_steps=1)  # chunks as short as allowed: many chunk ends between the triggers
    seen = {"periodic": [], "chunk": [], "events": []}
    sim.writers.append(CustomWriter(lambda s: seen["periodic"].append(s.step), Periodic(1700, phase=300)))
    sim.writers.append(CustomWriter(lambda s: seen["chunk"].append(s.step)))
    # a writer reads the public state: the collision events so far only grow
    sim.writers.append(CustomWriter(lambda s: seen["events"].append(len(s.collision_events()[0])),
                                    Periodic(500)))
    res = sim.run()
    n = sim.n_steps
    assert seen["periodic"] == list(range(300, n + 1, 1700)) == [300, 2000, 3700, 5400]
    assert seen["chunk"][-1] == n and seen["chunk"] == sorted(set(seen["chunk"]))
    assert set(seen["periodic"]) <= set(seen["chunk"])  # a trigger step ends a chunk
    assert seen["events"] == sorted(seen["events"]) and seen["events"][-1] == len(res.events[0])
    _same(plain, res)


def test_a_writer_can_stop_the_run_and_its_result_is_the_state_so_far():
    sim = _sim()
    sim.writers.append(CustomWriter(lambda s: s.step >= 2000, Periodic(1000)))
    res = sim.run()
    assert sim.step == 2000 < sim.n_steps and res.run["steps_done"] == 2000
    assert np.isnan(res.F_mean).all()  # the averaging window has not ended
    sim.writers.clear()
    _same(sim.run(), _sim().run())  # and it goes on where it stopped, bitwise


def test_start_and_finish_frame_every_run_even_a_stopped_one():
    calls = []

    class Log(Writer):
        trigger = Periodic(3000)

        def start(self, sim):
            calls.append(("start", sim.step))

        def write(self, sim):
            calls.append(("write", sim.step))
            return True

        def finish(self, sim):
            calls.append(("finish", sim.step))

    sim = _sim()
    sim.writers.append(Log())
    sim.run()
    assert calls == [("start", 0), ("write", 3000), ("finish", 3000)]


def test_a_checkpointer_writer_resumes_bitwise(tmp_path):
    path = str(tmp_path / "ck.npz")
    whole = _sim().run()
    sim = _sim()
    sim.writers.append(Checkpointer(path, trigger=Periodic(2500)))
    sim.writers.append(CustomWriter(lambda s: s.step >= 2500, Periodic(2500)))  # stop after the first write
    sim.run()
    resumed, meta = load_checkpoint(path)
    assert meta["step"] == resumed.step == 2500
    _same(resumed.run(), whole)


def test_the_checkpointer_writes_the_end_of_the_protocol_once(tmp_path, monkeypatch):
    from taifric import checkpoint
    writes = []
    real = checkpoint.save_checkpoint
    monkeypatch.setattr(checkpoint, "save_checkpoint", lambda sim, p, extra=None: (writes.append(sim.step),
                                                                                    real(sim, p, extra)))
    sim = _sim()
    sim.writers.append(Checkpointer(str(tmp_path / "a.npz"), trigger=Periodic(2000)))
    sim.run()
    assert writes == [2000, 4000, 6000]  # n_steps = 6000 is a trigger step: not written twice
    writes.clear()
    sim = _sim()
    sim.writers.append(Checkpointer(str(tmp_path / "b.npz")))  # no trigger: the end only
    sim.run()
    assert writes == [6000]
