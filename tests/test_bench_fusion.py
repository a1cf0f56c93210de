"""finger3d bench's three-view fusion row (issue 21's time goal beside the single-view pipeline)."""
import json


def test_bench_times_the_fusion_beside_the_single_view_pipeline(tmp_path, capsys):
    from finger3d.cli import main

    out = tmp_path / "bench.json"
    code = main(["bench", "--repeats", "1", "--nonparametric-repeats", "0", "--batch-images", "0",
                 "--no-runtimes", "--no-photos", "--export-repeats", "0", "--fusion-repeats", "1",
                 "--json", str(out)])
    assert code == 0
    fusion = json.loads(out.read_text())["fusion"]
    assert fusion["capture"].startswith("ds1 1_1")
    assert fusion["fused_cpu"] > fusion["single_cpu"] > 0      # three views cost more than one
    assert "three-view fusion" in capsys.readouterr().out
