"""The DataFlash writer: messages packed one at a time and vectorised give the same bytes, pymavlink's DFReader reads
them with the units the formats declare, and bad values are refused naming the column, the row and the value."""

import numpy as np
import pytest

from mavlink_bridge.dataflash import DataFlashError, DataFlashWriter, Format, interleave, pack
from mavlink_bridge.dataflash_read import DataFlashReadError, read_dataflash

POS = Format(72, "POS", "QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt", "sDUmmm", "FGG000")
EVT = Format(200, "EVT", "QBhcN", "TimeUS,Id,Slot,Cm,Name")


def test_vectorised_packing_gives_the_bytes_of_one_message_at_a_time():
    t = np.arange(6, dtype=np.uint64) * 20_000
    lat, lon = -35.36 + np.arange(6) * 1.23e-6, np.full(6, 149.165230)
    alt = 584.0 + np.arange(6) / 3
    one = DataFlashWriter([POS, EVT])
    for k in range(6):
        one.write("POS", int(t[k]), lat[k], lon[k], alt[k], 1.0, 2.0)
        one.write("EVT", int(t[k]), k, k - 3, 1.5 * k, f"e{k}")
    many = DataFlashWriter([POS, EVT])
    rows = interleave(pack(POS, t, lat, lon, alt, np.ones(6), np.full(6, 2.0)),
                      pack(EVT, t, np.arange(6), np.arange(6) - 3, 1.5 * np.arange(6), [f"e{k}" for k in range(6)]))
    many.write_block(rows.tobytes(), 12)
    assert one.to_bytes() == many.to_bytes() and many.count == one.count == 12 + 8  # + UNIT/MULT/FMTU


def test_dfreader_reads_the_values_and_the_units_declared():
    w = DataFlashWriter([POS, EVT], time_us=5)
    w.write("POS", 1_000_000, -35.3632611, 149.1652301, 584.25, 0.25, 0.5)
    w.write("EVT", 1_000_000, 7, -1, -2.5, "brake")
    lt = read_dataflash(w.to_bytes(), ["POS", "EVT", "UNIT", "FMTU"])
    assert lt["POS"]["Lat"].tolist() == [-35.3632611] and lt["POS"]["Alt"].tolist() == [584.25]
    assert lt["EVT"]["Cm"].tolist() == [-2.5] and list(lt["EVT"]["Name"]) == ["brake"]
    assert "deglatitude" in list(lt["UNIT"]["Label"]) and list(lt["FMTU"]["UnitIds"]) == ["sDUmmm"]
    assert lt["FMTU"]["TimeUS"].tolist() == [5] and "EVT" in lt.formats and lt.count("POS") == 1


def test_values_a_format_cannot_hold_are_refused_naming_column_row_and_value():
    with pytest.raises(DataFlashError, match=r"EVT.Slot: 40000 \(row 2\) out of range for format 'h'"):
        pack(EVT, np.zeros(3), np.zeros(3), [0, 1, 40000], np.zeros(3), ["a"] * 3)
    with pytest.raises(DataFlashError, match=r"POS.Lat: nan \(row 0\) is not finite"):
        pack(POS, [0], [np.nan], [0.0], [0.0], [0.0], [0.0])
    with pytest.raises(DataFlashError, match="EVT.Id: 300 out of range"):
        DataFlashWriter([EVT]).write("EVT", 0, 300, 0, 0.0, "x")
    with pytest.raises(DataFlashError, match="interleave: lengths"):
        interleave(pack(EVT, [0], [0], [0], [0.0], ["a"]), pack(EVT, [], [], [], [], []))
    with pytest.raises(DataFlashError, match="units 'sx'"):
        Format(201, "BAD", "QB", "TimeUS,Id", "sx", "F-")
    with pytest.raises(DataFlashError, match="units and mults go together"):
        Format(201, "BAD", "QB", "TimeUS,Id", "s-")


def test_the_reader_refuses_what_is_not_dataflash():
    with pytest.raises(DataFlashReadError, match="empty"):
        read_dataflash(b"", ["POS"])
    with pytest.raises(DataFlashReadError, match="not a DataFlash log"):
        read_dataflash(b"\x01\x02\x03\x04", ["POS"])
