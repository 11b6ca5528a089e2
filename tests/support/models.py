"""Edited copies of the shipped model."""



# ------------------------------------------------------------------------------ the model, checked on load
def edited_model(tmp_path, *edits: tuple[str, str]):
    """A copy of the shipped model with each ``(old, new)`` replacement made once."""
    from workbench.plant.model import default_model_path

    text = default_model_path().read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / "sam.xml"
    path.write_text(text)
    return path
