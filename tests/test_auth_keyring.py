"""The host's keyring (host/canbus/auth.py): written private, read back the same, refused with a
message naming what is wrong."""
from __future__ import annotations

import pytest

from host.canbus.auth import Keyring
from host.canbus.errors import AuthError


def test_a_keyring_written_is_private_and_reads_back_the_same(tmp_path):
    keys = Keyring.generate([1, 2, 7])
    path = keys.write(tmp_path / "robot.keys.toml")
    assert path.stat().st_mode & 0o777 == 0o600
    assert Keyring.load(path) == keys
    drive = keys.write_drive_file(7, tmp_path / "node7.keys")
    assert drive.stat().st_mode & 0o777 == 0o600
    text = drive.read_text()
    assert f"drive_key = {keys.drive_keys[7].hex()}" in text and f"cycle_key = {keys.cycle_key.hex()}" in text


def test_two_generated_keyrings_share_no_key():
    a, b = Keyring.generate([1, 2]), Keyring.generate([1, 2])
    assert len({a.cycle_key, b.cycle_key, *a.drive_keys.values(), *b.drive_keys.values()}) == 6


@pytest.mark.parametrize("text,needle", [
    ('cycle_key = "00"\n', "cycle_key is 1 bytes"),
    ('[drive_keys]\n1 = "' + "00" * 16 + '"\n', "cycle_key"),
    ('cycle_key = "' + "zz" * 16 + '"\n', "non-hexadecimal"),
    ("cycle_key = \n", "expected cycle_key"),
])
def test_a_bad_keyring_is_refused_naming_the_problem(tmp_path, text, needle):
    p = tmp_path / "k.toml"
    p.write_text(text)
    p.chmod(0o600)
    with pytest.raises(AuthError, match=needle):
        Keyring.load(p)


def test_a_keyring_others_can_read_is_refused(tmp_path):
    p = Keyring.generate([1]).write(tmp_path / "k.toml")
    p.chmod(0o644)
    with pytest.raises(AuthError, match=r"readable by others \(mode 644\): chmod 600 it"):
        Keyring.load(p)


def test_a_missing_keyring_says_so(tmp_path):
    with pytest.raises(AuthError, match="no such file"):
        Keyring.load(tmp_path / "none.toml")


def test_no_drive_key_file_for_a_node_without_a_key(tmp_path):
    with pytest.raises(AuthError, match="no key for node 3"):
        Keyring.generate([1]).write_drive_file(3, tmp_path / "n3.keys")
