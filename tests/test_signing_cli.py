"""`a2g-isac upload --signing-key FILE` keeps the GCS's signing state beside the key (replays from an
earlier session are refused by the GCS too); loopback UDP on 127.0.0.1."""

import json


def test_upload_with_a_key_file_persists_the_gcs_signing_state(case1, tmp_path, capsys):
    from sim.cli import main
    from tests.test_bridge_loopback import KEY, SimVehicle

    from planner.schemes import get_scheme

    key = tmp_path / "key.bin"
    key.write_bytes(KEY)
    path = tmp_path / "plan.json"
    path.write_text(get_scheme("fhf").plan(case1).to_json())
    alice, jack = SimVehicle(case1.alice_sysid, case1, key=KEY), SimVehicle(case1.jack_sysid, case1, key=KEY)
    try:
        args = ["upload", str(path), "--alice", alice.conn, "--jack", jack.conn, "--signing-key", str(key),
                "--timeout", "0.2", "--item-timeout", "0.05", "--quiet"]
        assert main(args) == 0, capsys.readouterr().err
        state = json.loads((tmp_path / "key.bin.gcs.state").read_text())
        assert state["clean"] and state["local_timestamp"] > 0
        systems = {(s["system"], s["component"]) for s in state["streams"]}
        assert {(case1.alice_sysid, 1), (case1.jack_sysid, 1)} <= systems  # both vehicles' streams remembered
        assert main(args) == 0  # a second session starts from the saved state
    finally:
        alice.close()
        jack.close()
