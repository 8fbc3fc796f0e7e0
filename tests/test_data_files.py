"""Files under data/ are exactly what the documented commands produce."""

from conftest import REPO, run_cli


def test_star_csv_regenerates_identically(tmp_path):
    out = tmp_path / "star.csv"
    run_cli("generate-curve", "--shape", "star", "--n", "150", "--noise", "0.01", "--seed", "5", "-o", out)
    assert out.read_bytes() == (REPO / "data" / "curves" / "star.csv").read_bytes()
