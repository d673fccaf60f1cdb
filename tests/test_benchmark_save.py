"""The save benchmark runs, and its table is what the README's numbers come from."""

import json

from benchmarks.save import main


def test_save_benchmark_measures_every_container_and_writes_json(tmp_path, capsys):
    out = tmp_path / "save.json"
    assert main(["--horizon", "0.05", "--repetitions", "1", "--dir", str(tmp_path), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    names = [row["container"] for row in report["rows"]]
    assert names[:3] == ["npz deflate-6 (savez_compressed)", "npz stored (save, default)",
                         "npz deflate-1 (save compress)"]
    for row in report["rows"]:
        assert row["size_mb"] > 0 and row["save_s"] > 0 and row["raw_load_s"] > 0
        assert (row["load_s"] is None) == row["container"].startswith("Arrow")
    stored = report["rows"][1]
    assert stored["size_mb"] > report["rows"][2]["size_mb"]  # deflate finds the smooth series
    assert "npz stored (save, default)" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["save.json"]  # its scratch files are gone
