"""SampledTopic: every call counted, at most max_per_s records per second of log time written."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from rpbc_dist.logs.encoding import b64_field
from rpbc_dist.logs.sampled import SampledTopic
from rpbc_dist.logs.scan import read_records
from rpbc_dist.logs.writer import McapLog

S = 1_000_000_000


def test_rate_limit_counts_and_sample_fields(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    with McapLog(path) as log:
        rej = log.sampled("/net/rejected", max_per_s=10, burst=5)
        assert log.sampled("/net/rejected", max_per_s=99) is rej  # one per topic
        # 10 s of a 1 kHz flood: a burst of 5, then 10 per second
        n_ok = sum(
            rej.log_bytes(b"\xff" * 8, k * S // 1000, fields={"reason": "run"})
            for k in range(10_000)
        )
        assert rej.counts() == {"seen": 10_000, "written": n_ok, "skipped": 10_000 - n_ok}
        assert 5 + 10 * 10 - 2 <= n_ok <= 5 + 10 * 10
        assert log.sampling() == {"/net/rejected": rej.counts()}
    recs = [r[4] for r in read_records(path)]
    assert len(recs) == n_ok
    assert [r["sample_seen"] for r in recs[:5]] == [1, 2, 3, 4, 5]
    assert all(r["sample_skipped"] == 0 for r in recs[:5])
    assert sum(r["sample_skipped"] for r in recs) + len(recs) == recs[-1]["sample_seen"]
    assert recs[0]["reason"] == "run" and b64_field(recs[0]["data"]) == b"\xff" * 8
    gaps = [b["sample_seen"] - a["sample_seen"] for a, b in zip(recs[5:], recs[6:])]
    assert all(99 <= g <= 101 for g in gaps)  # one in 100 at 10/s out of 1 kHz


def test_json_records_quiet_periods_and_time_going_back(tmp_path: Path) -> None:
    path = tmp_path / "j.mcap"
    with McapLog(path) as log:
        s = SampledTopic(log, "/x", max_per_s=2)  # burst 2
        assert [s.log({"i": i}, 0) for i in range(4)] == [True, True, False, False]
        assert s.log({"i": 4}, -5 * S) is False  # earlier log time: no refill
        assert s.log({"i": 5}, 10 * S) and s.log({"i": 6}, 10 * S)  # refilled (capped at 2)
        assert s.log({"i": 7}, 10 * S) is False
    recs = [r[4] for r in read_records(path)]
    assert [r["i"] for r in recs] == [0, 1, 5, 6]
    assert recs[2]["sample_skipped"] == 3 and recs[2]["sample_seen"] == 6
    with pytest.raises(ValueError):
        SampledTopic(log, "/y", max_per_s=0)


def test_counts_are_exact_from_several_threads(tmp_path: Path) -> None:
    with McapLog(tmp_path / "t.mcap") as log:
        s = log.sampled("/net/rejected", max_per_s=1000)

        def flood(w: int) -> None:
            for k in range(20_000):
                s.log({"w": w}, k * 1000)

        ths = [threading.Thread(target=flood, args=(w,)) for w in range(4)]
        for th in ths:
            th.start()
        for th in ths:
            th.join()
        c = s.counts()
    assert c["seen"] == 80_000 and c["written"] + c["skipped"] == 80_000
    assert log.records_written == c["written"]
