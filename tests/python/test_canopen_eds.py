"""canopen/ehps-drive.eds, the emulated CiA 402 drive's EDS, loads in python-canopen 2.4.1 and says
what the Rust object dictionary (canopen/src/drive/od.rs) does."""
import pathlib

import canopen
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
EDS = ROOT / "canopen" / "ehps-drive.eds"
NODE_ID = 4


@pytest.fixture(scope="module")
def od():
    return canopen.import_od(str(EDS), NODE_ID)


def test_device_type_is_a_cia_402_drive(od):
    var = od[0x1000]
    assert var.default == 0x00020192
    assert var.default & 0xFFFF == 402
    assert not var.writable


def test_statusword_is_read_only_and_mappable(od):
    sw = od[0x6041]
    assert sw.access_type == "ro"
    assert sw.readable and not sw.writable
    assert sw.pdo_mappable
    assert sw.data_type == canopen.objectdictionary.UNSIGNED16


def test_target_velocity_is_writable_and_mappable(od):
    tv = od[0x60FF]
    assert tv.writable and tv.pdo_mappable
    assert tv.data_type == canopen.objectdictionary.INTEGER32
    assert od[0x6040].writable and od[0x6040].pdo_mappable


def test_supported_drive_modes_are_pv_and_csv(od):
    modes = od[0x6502].default
    assert modes == 0x104
    assert modes & (1 << (3 - 1)), "profile velocity"
    assert modes & (1 << (9 - 1)), "cyclic synchronous velocity"
    assert not modes & (1 << (1 - 1)), "no profile position"


def test_pdo_parameters_follow_the_node_id(od):
    assert od[0x1400][1].default == 0x200 + NODE_ID
    assert od[0x1800][1].default == 0x40000180 + NODE_ID
    assert od[0x1801][1].default == 0xC0000280 + NODE_ID, "TPDO2 not valid"
    assert od[0x1A00][0].default == 1 and od[0x1A00][1].default == 0x60410010
    assert [od[0x1601][i].default for i in (1, 2)] == [0x60400010, 0x60600008]
    assert len(od[0x1600]) == 9


def test_heartbeat_and_connection_loss_objects(od):
    assert od[0x1017].default == 0 and od[0x1017].writable
    assert od[0x1016][1].data_type == canopen.objectdictionary.UNSIGNED32
    assert od[0x6007].default == 1 and od[0x6007].data_type == canopen.objectdictionary.INTEGER16
    assert od[0x1029][1].default == 0
    assert od[0x1008].default == "ehps emulated CiA 402 drive"
    assert od.device_information.nr_of_RXPDO == 2 and od.device_information.nr_of_TXPDO == 2
