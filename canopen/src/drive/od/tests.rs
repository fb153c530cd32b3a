//! The dictionary's defaults and CANopenNode's checks, object by object.

use super::*;

fn od() -> DriveOd {
    DriveOd::new(4)
}

fn w(od: &mut DriveOd, index: u16, sub: u8, v: u32, len: usize) -> Result<(), AbortCode> {
    od.write(index, sub, &v.to_le_bytes()[..len])
}

#[test]
fn defaults_follow_the_node_id() {
    let od = od();
    assert_eq!(od.read(0x1000, 0), Ok(vec![0x92, 0x01, 0x02, 0x00]));
    assert_eq!(od.get(0x1400, 1), 0x204);
    assert_eq!(od.get(0x1401, 1), 0x8000_0304);
    assert_eq!(od.get(0x1800, 1), 0x4000_0184);
    assert_eq!(od.get(0x1801, 1), 0xC000_0284);
    assert_eq!(
        od.pdo_entries(PdoKind::Rpdo(2)),
        vec![MappingEntry::new(0x6040, 0, 16), MappingEntry::new(0x6060, 0, 8)]
    );
    assert_eq!(od.pdo_comm(PdoKind::Tpdo(1)), Some((0x4000_0184, 0xFF)));
    assert_eq!(od.read(0x1008, 0), Ok(b"ehps emulated CiA 402 drive".to_vec()));
    assert_eq!(od.get(0x6502, 0), 0x104);
    assert_eq!(od.get(0x6007, 0), 1);
    assert_eq!(DriveOd::new(0x7F).get(0x1400, 1), 0x27F);
}

#[test]
fn missing_objects_read_only_objects_and_wrong_lengths() {
    let mut od = od();
    assert_eq!(od.read(0x2000, 0), Err(AbortCode::NO_OBJECT));
    assert_eq!(od.read(0x1018, 5), Err(AbortCode::NO_SUB_INDEX));
    assert_eq!(w(&mut od, 0x6041, 0, 0x27, 2), Err(AbortCode::READ_ONLY));
    assert_eq!(w(&mut od, 0x1000, 0, 0, 4), Err(AbortCode::READ_ONLY));
    assert_eq!(od.write(0x1008, 0, b"x"), Err(AbortCode::READ_ONLY));
    assert_eq!(w(&mut od, 0x1018, 0, 4, 1), Err(AbortCode::READ_ONLY));
    assert_eq!(w(&mut od, 0x6040, 0, 6, 1), Err(AbortCode::LENGTH_TOO_LOW));
    assert_eq!(w(&mut od, 0x6040, 0, 6, 3), Err(AbortCode::LENGTH_TOO_HIGH));
    assert_eq!(w(&mut od, 0x6040, 0, 6, 2), Ok(()));
    assert_eq!(od.get(0x6040, 0), 6);
    assert_eq!(od.write(0x60FF, 0, &(-9549i32).to_le_bytes()), Ok(()));
    assert_eq!(od.get(0x60FF, 0), -9549);
}

#[test]
fn values_out_of_range_are_refused_with_0x06090030() {
    let mut od = od();
    assert_eq!(od.write(0x6060, 0, &[1]), Err(AbortCode::VALUE_RANGE), "profile position not supported");
    assert_eq!(od.write(0x6060, 0, &[9]), Ok(()));
    assert_eq!(od.write(0x6060, 0, &[3]), Ok(()));
    assert_eq!(od.write(0x6060, 0, &[0]), Ok(()), "no mode");
    let mut pv_only = DriveOd::new(4).with_supported_modes(0x4);
    assert_eq!(pv_only.read(0x6502, 0), Ok(vec![4, 0, 0, 0]));
    assert_eq!(pv_only.write(0x6060, 0, &[9]), Err(AbortCode::VALUE_RANGE));
    assert_eq!(od.write(0x6007, 0, &4i16.to_le_bytes()), Err(AbortCode::VALUE_RANGE));
    assert_eq!(od.write(0x6007, 0, &(-1i16).to_le_bytes()), Err(AbortCode::VALUE_RANGE));
    assert_eq!(od.write(0x605A, 0, &9i16.to_le_bytes()), Err(AbortCode::VALUE_RANGE));
    assert_eq!(od.write(0x1029, 1, &[3]), Err(AbortCode::VALUE_RANGE));
    assert_eq!(w(&mut od, 0x1016, 1, 0x0164_012C, 4), Err(AbortCode::VALUE_RANGE), "reserved bits 24..31");
    assert_eq!(w(&mut od, 0x1016, 1, 0x0064_012C, 4), Ok(()));
    assert_eq!(w(&mut od, 0x1005, 0, 0x4000_0080, 4), Err(AbortCode::VALUE_RANGE), "not a SYNC producer");
}

#[test]
fn mappings_change_only_while_the_pdo_is_invalid() {
    let mut od = od();
    // Valid RPDO1: CANopenNode refuses any mapping write with 0x06010000.
    assert_eq!(w(&mut od, 0x1600, 0, 0, 1), Err(AbortCode::UNSUPPORTED_ACCESS));
    assert_eq!(w(&mut od, 0x1600, 2, 0x60FF_0020, 4), Err(AbortCode::UNSUPPORTED_ACCESS));
    // A valid PDO keeps its identifier.
    assert_eq!(w(&mut od, 0x1400, 1, 0x205, 4), Err(AbortCode::VALUE_RANGE));
    assert_eq!(w(&mut od, 0x1400, 1, 0x8000_0204, 4), Ok(()));
    // Invalid: entries only while the count is 0.
    assert_eq!(w(&mut od, 0x1600, 2, 0x60FF_0020, 4), Err(AbortCode::UNSUPPORTED_ACCESS));
    assert_eq!(w(&mut od, 0x1600, 0, 0, 1), Ok(()));
    assert_eq!(w(&mut od, 0x1600, 1, 0x6041_0010, 4), Err(AbortCode::NOT_MAPPABLE), "statusword is not an RPDO object");
    assert_eq!(w(&mut od, 0x1600, 1, 0x6083_0020, 4), Err(AbortCode::NOT_MAPPABLE), "not mappable");
    assert_eq!(w(&mut od, 0x1600, 1, 0x6040_0008, 4), Err(AbortCode::NOT_MAPPABLE), "wrong length");
    assert_eq!(w(&mut od, 0x1600, 1, 0x2000_0010, 4), Err(AbortCode::NOT_MAPPABLE), "no such object");
    for sub in 1..=3 {
        assert_eq!(w(&mut od, 0x1600, sub, 0x60FF_0020, 4), Ok(()));
    }
    assert_eq!(w(&mut od, 0x1600, 0, 3, 1), Err(AbortCode::PDO_LENGTH_EXCEEDED), "96 bits");
    assert_eq!(w(&mut od, 0x1600, 0, 9, 1), Err(AbortCode::VALUE_RANGE));
    assert_eq!(w(&mut od, 0x1600, 0, 4, 1), Err(AbortCode::NOT_MAPPABLE), "entry 4 is empty");
    assert_eq!(w(&mut od, 0x1600, 1, 0x6040_0010, 4), Ok(()));
    assert_eq!(w(&mut od, 0x1600, 0, 2, 1), Ok(()));
    assert_eq!(w(&mut od, 0x1400, 2, 245, 1), Err(AbortCode::VALUE_RANGE), "reserved transmission type");
    assert_eq!(w(&mut od, 0x1400, 2, 1, 1), Ok(()));
    assert_eq!(w(&mut od, 0x1400, 1, 0xA000_0204, 4), Err(AbortCode::VALUE_RANGE), "29-bit");
    assert_eq!(w(&mut od, 0x1400, 1, 0x701, 4), Err(AbortCode::VALUE_RANGE), "a heartbeat COB-ID");
    assert_eq!(w(&mut od, 0x1400, 1, 0x204, 4), Ok(()));
    assert_eq!(
        od.pdo_entries(PdoKind::Rpdo(1)),
        vec![MappingEntry::new(0x6040, 0, 16), MappingEntry::new(0x60FF, 0, 32)]
    );
    assert_eq!(od.pdo_comm(PdoKind::Rpdo(1)), Some((0x204, 1)));
    // TPDOs take what the drive produces, not the controlword.
    assert_eq!(w(&mut od, 0x1800, 1, 0xC000_0184, 4), Ok(()));
    assert_eq!(w(&mut od, 0x1A00, 0, 0, 1), Ok(()));
    assert_eq!(w(&mut od, 0x1A00, 1, 0x6040_0010, 4), Err(AbortCode::NOT_MAPPABLE));
    assert_eq!(w(&mut od, 0x1A00, 1, 0x606C_0020, 4), Ok(()));
}

#[test]
fn resets_restore_their_areas() {
    let mut od = od();
    w(&mut od, 0x1017, 0, 100, 2).unwrap();
    w(&mut od, 0x6083, 0, 7, 4).unwrap();
    od.reset_communication();
    assert_eq!((od.get(0x1017, 0), od.get(0x6083, 0)), (0, 7), "communication area only");
    od.reset_node();
    assert_eq!(od.get(0x6083, 0), 1000);
    let mut pv_only = DriveOd::new(4).with_supported_modes(0x4);
    pv_only.reset_node();
    assert_eq!(pv_only.get(0x6502, 0), 4, "the drive's own modes survive a reset");
}

#[test]
fn the_table_is_consistent() {
    let mut last = 0;
    for o in OBJECTS {
        assert!(o.index > last, "ascending 0x{:04X}", o.index);
        last = o.index;
        assert!(!o.subs.is_empty());
        if o.kind == ObjectKind::Var {
            assert_eq!((o.subs.len(), o.subs[0].sub, o.subs[0].name), (1, 0, o.name));
        } else if (0x1600..=0x17FF).contains(&o.index) || (0x1A00..=0x1BFF).contains(&o.index) {
            // A mapping's sub-index 0 counts the mapped objects, not the sub-indexes.
            assert_eq!(o.subs.len(), 9, "0x{:04X}", o.index);
            assert!(default_bytes(&o.subs[0], 4)[0] <= 8);
        } else {
            assert_eq!(o.subs[0].data_type, DataType::Unsigned8, "0x{:04X}:00", o.index);
            let highest = default_bytes(&o.subs[0], 4)[0];
            assert_eq!(usize::from(highest) + 1, o.subs.len(), "0x{:04X}:00 counts its subs", o.index);
        }
        for s in o.subs {
            if let DefaultValue::Int(v) = s.default {
                let n = s.data_type.size().unwrap() * 8;
                let fits = if s.data_type.is_signed() {
                    v >= -(1 << (n - 1)) && v < (1 << (n - 1))
                } else {
                    v >= 0 && v < (1i64 << n)
                };
                assert!(fits, "0x{:04X}:{:02X}", o.index, s.sub);
            }
        }
    }
}
