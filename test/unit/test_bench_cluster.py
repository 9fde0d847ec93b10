"""mrf_bench item 7 (bench_cluster): its table rows and options. The item itself starts two
Dask clusters and maps 8 bags, so it runs in the benchmark only (`make bench`, or
`python -m mrf_occupancy_ros.bench.cluster`); speed is never asserted here."""

import pytest

from mrf_occupancy_ros.bench import cluster as bench_cluster
from mrf_occupancy_ros.bench import main as bench

RESULT = {
    "bags": 8,
    "bag": "office",
    "scans": 4160,
    "seconds": {"in_process": 4.2, "workers_1": 4.4, "workers_2": 2.4},
    "speed_up_2_over_1_worker": 1.83,
    "speed_up_2_over_1_worker_best": 1.9,
    "speed_up_2_workers_over_in_process": 1.75,
    "jobs_2_end_to_end_s": 9.5,
    "load_average_before": [0.31, 0.5, 0.7],
}


def test_the_table_rows_give_the_times_the_speed_up_and_the_load():
    rows = bench_cluster.table_rows(RESULT)
    assert rows[0] == (
        "7. 8 office bags (4160 scans): s in-process / 1 Dask worker / 2 workers",
        "4.20 / 4.40 / 2.40",
        "",
    )
    assert rows[1] == (
        "7. speed-up, 2 Dask workers over 1: medians (best rounds)",
        "1.83 (1.90), load 0.3",
        ">= 1.7",
    )
    assert rows[2][1] == "9.50"


@pytest.mark.parametrize("argv", [["--scale-out", "1"], ["--scale-out", "-2"]])
def test_scale_out_needs_two_bags_or_none(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        bench.main(["--out", str(tmp_path), *argv])
    assert exit_info.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
