"""``bench live``'s transport floor: one estimate-shaped put per force sample, nothing else."""

from __future__ import annotations

import json
import threading

from streamosr.io.zenoh.config import open_session
from streamosr.io.zenoh.streams import RobotPublisher, decode_attachment
from streamosr_haptics.workflows.bench.floor import FloorWorker, main

from .conftest import wait_for
from .test_transport import FORCE, cdr_batch


def test_floor_echoes_each_force_sample_as_the_workers_estimate(router):
    worker_s, robot_s, sub_s = (open_session(mode="client", connect=router) for _ in range(3))
    got: list[tuple[str, dict, int]] = []
    lock = threading.Lock()

    def cb(s):
        with lock:
            got.append((str(s.key_expr), json.loads(s.payload.to_bytes()),
                        decode_attachment(s.attachment.to_bytes()).log_time))

    sub = sub_s.declare_subscriber("streamosr/*/out/**", cb)
    worker = FloorWorker(worker_s).start()
    pub = RobotPublisher(robot_s, "arm-7")
    try:
        fp = pub._publisher("force")
        assert wait_for(lambda: fp.matching_status.matching, 10.0), "the floor did not subscribe"
        stamps = [10**9 + k * 10_000_000 for k in range(5)]
        for t in stamps:
            pub.put("force", cdr_batch(t), t, schema=FORCE)
            pub.put("position", cdr_batch(t), t, schema="streamosr_msgs/msg/PositionBatch")
        assert wait_for(lambda: len(got) >= len(stamps), 10.0), got
        wait_for(lambda: False, 0.3)  # nothing more comes: positions are not echoed
        with lock:
            assert [g[0] for g in got] == ["streamosr/arm-7/out/estimate/indent"] * len(stamps)
            assert [g[1]["t_ns"] for g in got] == [g[2] for g in got] == stamps
        assert worker.published == len(stamps)
    finally:
        worker.stop()
        worker.hub.close()
        sub.undeclare()
        pub.close()
        for s in (worker_s, robot_s, sub_s):
            s.close()


def test_floor_usage_error_is_exit_2(capsys):
    assert main([]) == 2
    assert "ENDPOINT" in capsys.readouterr().err


def test_floor_nice_out_of_range_is_exit_2_before_connecting(capsys):
    assert main(["tcp/127.0.0.1:1", "--nice", "40"]) == 2
    assert "--nice 40: expected a nice value from -20" in capsys.readouterr().err


def test_floor_nice_that_is_not_a_number_is_exit_2(capsys):
    assert main(["tcp/127.0.0.1:1", "--nice", "high"]) == 2
    assert "--nice: invalid int value: 'high'" in capsys.readouterr().err


def test_floor_that_cannot_connect_is_exit_2_one_line(capsys):
    assert main(["tcp/127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("live_floor: cannot open a zenoh session") and "Traceback" not in err


def test_floor_cpu_latency_out_of_range_is_exit_2_before_connecting(capsys):
    assert main(["tcp/127.0.0.1:1", "--cpu-latency-us", "-2"]) == 2
    assert "--cpu-latency-us: expected microseconds (0 or more) or 'off', got '-2'" in capsys.readouterr().err
