"""The benchmarks rewrite only the generated block of a document, never the prose around it."""

from benchmarks._docs import write_between_markers

B, E = "<!-- t:begin -->", "<!-- t:end -->"


def test_block_between_markers_is_replaced_and_prose_kept(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text(f"# Title\nintro\n{B}\nold table\n{E}\nclosing words\n")
    write_between_markers(doc, "new table", B, E)
    assert doc.read_text() == f"# Title\nintro\n{B}\nnew table\n{E}\nclosing words\n"


def test_missing_file_or_markers_writes_just_the_block(tmp_path):
    doc = tmp_path / "new.md"
    write_between_markers(doc, "t1", B, E)
    assert doc.read_text() == f"{B}\nt1\n{E}\n"
    doc.write_text(f"{E} before {B} only")   # end marker before begin: not a block
    write_between_markers(doc, "t2", B, E)
    assert doc.read_text() == f"{B}\nt2\n{E}\n"
