import pytest

from robodress.errors import UnknownNameError
from robodress.hal.dynamixel.registers import (
    Register,
    control_table,
    control_table_for_number,
    decode_hardware_error,
    decode_status_error,
    known_models,
    parse_model_file,
)


def test_tables_come_from_the_sdk_files():
    t = control_table("XM430-W350")
    assert t.number == 1020
    assert t.spec(Register.GOAL_POSITION).address == 116
    assert t.spec(Register.PRESENT_POSITION).size == 4 and t.spec("Present Position").signed
    assert t.spec(Register.HARDWARE_ERROR_STATUS).address == 70
    assert t.ticks_per_rev == 4096 and t.zero_ticks == 2048
    assert t.eeprom_end == 64
    assert t.indirect_banks == ((168, 224, 28), (578, 634, 28))
    assert control_table("xl430_w250").has(Register.PRESENT_LOAD)
    assert not control_table("XL430-W250").has(Register.PRESENT_CURRENT)
    assert control_table_for_number(1120).model == "XM540-W270"
    assert len(known_models()) > 50


def test_unknown_model_and_register_list_the_choices():
    with pytest.raises(UnknownNameError, match="XM430-W350"):
        control_table("XM999")
    with pytest.raises(UnknownNameError, match="Goal Position"):
        control_table("XM430-W350").spec("Goal Positon")


def test_error_decoding():
    assert decode_hardware_error(0x24) == ("overheating error", "overload error")
    assert decode_hardware_error(0x02) == ("unknown bits 0x02",)
    assert decode_status_error(0x87) == "access error, alert (hardware error)"
    assert decode_status_error(0) == ""


def test_parser_skips_headers_and_aliases():
    text = (
        "[type info]\nname\tvalue\nvalue_of_zero_radian_position\t0\n"
        "value_of_max_radian_position\t262144\nvalue_of_min_radian_position\t-262144\n"
        "[unit info]\nData Name\tvalue\tunit\tSign Type\nPresent Velocity\t0.01\trad/s\tsigned\n"
        "[control table]\nAddress\tSize\tData Name\n64\t1\tTorque Enable\n"
        "168\t2\tIndirect Address 1\n224\t1\tIndirect Data 1\n168\t2\tIndirect Address Write\n"
    )
    t = parse_model_file(text, "Y", 1)
    assert t.ticks_per_rev == 524288 and t.velocity_unit == 0.01
    assert "Indirect Address Write" in t.items and t.items["Indirect Address 1"].address == 168
    assert t.indirect_banks == ((168, 224, 28),)
