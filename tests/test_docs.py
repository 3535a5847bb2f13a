"""Generated documentation is current."""

from gcs_tools import gendocs


def test_generated_docs_are_current():
    for rel, make in gendocs.GENERATED.items():
        on_disk = (gendocs.ROOT / rel).read_text()
        assert on_disk == make(), f"{rel} is stale: run python -m gcs_tools.gendocs"
