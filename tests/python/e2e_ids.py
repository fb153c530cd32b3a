"""The E2E profile 2 data ID lists, read from protocol/ehps.dbc (the `E2EDataIDList` message
attribute, sixteen hex bytes indexed by the counter), for the Python tools that build frames."""
import functools
import pathlib

import cantools

ROOT = pathlib.Path(__file__).resolve().parents[2]


@functools.lru_cache(maxsize=None)
def _db():
    return cantools.database.load_file(str(ROOT / "protocol" / "ehps.dbc"))


def data_id_list(message_name: str) -> bytes:
    m = _db().get_message_by_name(message_name)
    text = m.dbc.attributes["E2EDataIDList"].value
    ids = bytes(int(b, 16) for b in text.split())
    assert len(ids) == 16, f"{message_name}: {text!r}"
    return ids
