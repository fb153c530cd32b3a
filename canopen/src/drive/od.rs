//! The emulated drive's object dictionary: one table ([`OBJECTS`]) that the values, the SDO
//! checks, the PDO mapping checks and `canopen/ehps-drive.eds` all follow.

use std::collections::BTreeMap;

use crate::pdo::{MappingEntry, PdoKind, COB_ID_EXTENDED, COB_ID_INVALID};
use crate::sdo::{AbortCode, ObjectDictionary};

/// CiA 301 data types (§7.1.6, the EDS `DataType` codes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataType {
    /// INTEGER8.
    Integer8 = 0x02,
    /// INTEGER16.
    Integer16 = 0x03,
    /// INTEGER32.
    Integer32 = 0x04,
    /// UNSIGNED8.
    Unsigned8 = 0x05,
    /// UNSIGNED16.
    Unsigned16 = 0x06,
    /// UNSIGNED32.
    Unsigned32 = 0x07,
    /// VISIBLE_STRING.
    VisibleString = 0x09,
}

impl DataType {
    /// Bytes of a value; `None` for a string.
    pub fn size(self) -> Option<usize> {
        match self {
            Self::Integer8 | Self::Unsigned8 => Some(1),
            Self::Integer16 | Self::Unsigned16 => Some(2),
            Self::Integer32 | Self::Unsigned32 => Some(4),
            Self::VisibleString => None,
        }
    }

    /// Whether values are two's complement.
    pub fn is_signed(self) -> bool {
        matches!(self, Self::Integer8 | Self::Integer16 | Self::Integer32)
    }
}

/// EDS access types (CiA 306 §4.6.3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Constant.
    Const,
    /// Read only.
    Ro,
    /// Read and write.
    Rw,
    /// Read and write, mappable into an RPDO ("write on process output").
    Rww,
}

impl Access {
    /// The EDS spelling.
    pub fn eds(self) -> &'static str {
        match self {
            Self::Const => "const",
            Self::Ro => "ro",
            Self::Rw => "rw",
            Self::Rww => "rww",
        }
    }

    /// Whether an SDO may write it.
    pub fn writable(self) -> bool {
        matches!(self, Self::Rw | Self::Rww)
    }
}

/// EDS object types (CiA 306 §4.6.3.2 `ObjectType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    /// VAR (0x7): sub-index 0 only.
    Var = 0x7,
    /// ARRAY (0x8): sub-index 0 counts entries of one type.
    Array = 0x8,
    /// RECORD (0x9): sub-index 0 counts entries of mixed types.
    Record = 0x9,
}

/// A default value as the EDS writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DefaultValue {
    /// An integer.
    Int(i64),
    /// `$NODEID+base`: the node-id added to a base.
    NodeIdPlus(u32),
    /// A string.
    Text(&'static str),
}

/// One sub-index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SubDef {
    /// Sub-index.
    pub sub: u8,
    /// Parameter name.
    pub name: &'static str,
    /// Data type.
    pub data_type: DataType,
    /// Access.
    pub access: Access,
    /// Whether it may be mapped into a PDO (RPDO for [`Access::Rww`] and [`Access::Rw`], TPDO for
    /// readable ones).
    pub pdo_mappable: bool,
    /// Value after a reset.
    pub default: DefaultValue,
}

/// One object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObjectDef {
    /// Index.
    pub index: u16,
    /// Parameter name.
    pub name: &'static str,
    /// Object type.
    pub kind: ObjectKind,
    /// Its sub-indexes, ascending.
    pub subs: &'static [SubDef],
}

const fn s(
    sub: u8,
    name: &'static str,
    data_type: DataType,
    access: Access,
    pdo_mappable: bool,
    default: DefaultValue,
) -> SubDef {
    SubDef { sub, name, data_type, access, pdo_mappable, default }
}

use Access::*;
use DataType::*;
use DefaultValue::*;

const HIGHEST: &str = "Highest sub-index supported";

const fn mapping(count: u8, e: [u32; 8]) -> [SubDef; 9] {
    const NAMES: [&str; 8] = [
        "Application object 1",
        "Application object 2",
        "Application object 3",
        "Application object 4",
        "Application object 5",
        "Application object 6",
        "Application object 7",
        "Application object 8",
    ];
    let mut subs = [s(0, "Number of mapped application objects in PDO", Unsigned8, Rw, false, Int(count as i64)); 9];
    let mut i = 0;
    while i < 8 {
        subs[i + 1] = s(i as u8 + 1, NAMES[i], Unsigned32, Rw, false, Int(e[i] as i64));
        i += 1;
    }
    subs
}

const fn rpdo_comm(cob: u32) -> [SubDef; 3] {
    [
        s(0, HIGHEST, Unsigned8, Ro, false, Int(2)),
        s(1, "COB-ID used by RPDO", Unsigned32, Rw, false, NodeIdPlus(cob)),
        s(2, "Transmission type", Unsigned8, Rw, false, Int(0xFF)),
    ]
}

const fn tpdo_comm(cob: u32) -> [SubDef; 3] {
    [
        s(0, HIGHEST, Unsigned8, Ro, false, Int(2)),
        s(1, "COB-ID used by TPDO", Unsigned32, Rw, false, NodeIdPlus(cob)),
        s(2, "Transmission type", Unsigned8, Rw, false, Int(0xFF)),
    ]
}

/// Device type: CiA 402 (0x0192), servo drive (0x0002 in the additional information).
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// 0x1018:01 vendor-ID: 0, none assigned (an emulator must not pose as a registered vendor).
pub const VENDOR_ID: u32 = 0;
/// 0x1018:02 product code: "EHPS" in ASCII.
pub const PRODUCT_CODE: u32 = 0x4548_5053;
/// 0x1018:03 revision number 1.0 (major in the high word).
pub const REVISION: u32 = 0x0001_0000;
/// 0x1018:04 serial number.
pub const SERIAL: u32 = 1;
/// 0x1008 manufacturer device name.
pub const DEVICE_NAME: &str = "ehps emulated CiA 402 drive";
/// 0x6502 default: profile velocity (bit 2) and cyclic synchronous velocity (bit 8).
pub const SUPPORTED_MODES: u32 = 0x0000_0104;

static D1000: [SubDef; 1] = [s(0, "Device type", Unsigned32, Ro, false, Int(DEVICE_TYPE as i64))];
static D1001: [SubDef; 1] = [s(0, "Error register", Unsigned8, Ro, true, Int(0))];
static D1005: [SubDef; 1] = [s(0, "COB-ID SYNC message", Unsigned32, Rw, false, Int(0x80))];
static D1008: [SubDef; 1] = [s(0, "Manufacturer device name", VisibleString, Const, false, Text(DEVICE_NAME))];
static D1016: [SubDef; 2] =
    [s(0, HIGHEST, Unsigned8, Ro, false, Int(1)), s(1, "Consumer heartbeat time 1", Unsigned32, Rw, false, Int(0))];
static D1017: [SubDef; 1] = [s(0, "Producer heartbeat time", Unsigned16, Rw, false, Int(0))];
static D1018: [SubDef; 5] = [
    s(0, HIGHEST, Unsigned8, Ro, false, Int(4)),
    s(1, "Vendor-ID", Unsigned32, Ro, false, Int(VENDOR_ID as i64)),
    s(2, "Product code", Unsigned32, Ro, false, Int(PRODUCT_CODE as i64)),
    s(3, "Revision number", Unsigned32, Ro, false, Int(REVISION as i64)),
    s(4, "Serial number", Unsigned32, Ro, false, Int(SERIAL as i64)),
];
static D1029: [SubDef; 2] =
    [s(0, HIGHEST, Unsigned8, Ro, false, Int(1)), s(1, "Communication error", Unsigned8, Rw, false, Int(0))];
static D1400: [SubDef; 3] = rpdo_comm(0x200);
static D1401: [SubDef; 3] = rpdo_comm(0x8000_0300);
static D1600: [SubDef; 9] = mapping(1, [0x6040_0010, 0, 0, 0, 0, 0, 0, 0]);
static D1601: [SubDef; 9] = mapping(2, [0x6040_0010, 0x6060_0008, 0, 0, 0, 0, 0, 0]);
static D1800: [SubDef; 3] = tpdo_comm(0x4000_0180);
static D1801: [SubDef; 3] = tpdo_comm(0xC000_0280);
static D1A00: [SubDef; 9] = mapping(1, [0x6041_0010, 0, 0, 0, 0, 0, 0, 0]);
static D1A01: [SubDef; 9] = mapping(2, [0x6041_0010, 0x6061_0008, 0, 0, 0, 0, 0, 0]);
static D6007: [SubDef; 1] = [s(0, "Abort connection option code", Integer16, Rw, false, Int(1))];
static D603F: [SubDef; 1] = [s(0, "Error code", Unsigned16, Ro, true, Int(0))];
static D6040: [SubDef; 1] = [s(0, "Controlword", Unsigned16, Rww, true, Int(0))];
static D6041: [SubDef; 1] = [s(0, "Statusword", Unsigned16, Ro, true, Int(0))];
static D605A: [SubDef; 1] = [s(0, "Quick stop option code", Integer16, Rw, false, Int(2))];
static D6060: [SubDef; 1] = [s(0, "Modes of operation", Integer8, Rww, true, Int(0))];
static D6061: [SubDef; 1] = [s(0, "Modes of operation display", Integer8, Ro, true, Int(0))];
static D606C: [SubDef; 1] = [s(0, "Velocity actual value", Integer32, Ro, true, Int(0))];
static D6083: [SubDef; 1] = [s(0, "Profile acceleration", Unsigned32, Rw, false, Int(1000))];
static D6084: [SubDef; 1] = [s(0, "Profile deceleration", Unsigned32, Rw, false, Int(1000))];
static D60FF: [SubDef; 1] = [s(0, "Target velocity", Integer32, Rww, true, Int(0))];
static D6502: [SubDef; 1] = [s(0, "Supported drive modes", Unsigned32, Ro, false, Int(SUPPORTED_MODES as i64))];

const fn v(index: u16, subs: &'static [SubDef; 1]) -> ObjectDef {
    ObjectDef { index, name: subs[0].name, kind: ObjectKind::Var, subs }
}

const fn o(index: u16, name: &'static str, kind: ObjectKind, subs: &'static [SubDef]) -> ObjectDef {
    ObjectDef { index, name, kind, subs }
}

/// Every object of the emulated drive, ascending by index.
pub static OBJECTS: &[ObjectDef] = &[
    v(0x1000, &D1000),
    v(0x1001, &D1001),
    v(0x1005, &D1005),
    v(0x1008, &D1008),
    o(0x1016, "Consumer heartbeat time", ObjectKind::Array, &D1016),
    v(0x1017, &D1017),
    o(0x1018, "Identity object", ObjectKind::Record, &D1018),
    o(0x1029, "Error behavior", ObjectKind::Array, &D1029),
    o(0x1400, "RPDO1 communication parameter", ObjectKind::Record, &D1400),
    o(0x1401, "RPDO2 communication parameter", ObjectKind::Record, &D1401),
    o(0x1600, "RPDO1 mapping parameter", ObjectKind::Record, &D1600),
    o(0x1601, "RPDO2 mapping parameter", ObjectKind::Record, &D1601),
    o(0x1800, "TPDO1 communication parameter", ObjectKind::Record, &D1800),
    o(0x1801, "TPDO2 communication parameter", ObjectKind::Record, &D1801),
    o(0x1A00, "TPDO1 mapping parameter", ObjectKind::Record, &D1A00),
    o(0x1A01, "TPDO2 mapping parameter", ObjectKind::Record, &D1A01),
    v(0x6007, &D6007),
    v(0x603F, &D603F),
    v(0x6040, &D6040),
    v(0x6041, &D6041),
    v(0x605A, &D605A),
    v(0x6060, &D6060),
    v(0x6061, &D6061),
    v(0x606C, &D606C),
    v(0x6083, &D6083),
    v(0x6084, &D6084),
    v(0x60FF, &D60FF),
    v(0x6502, &D6502),
];

/// The PDOs the drive has: RPDO1..2 and TPDO1..2.
pub const PDOS: [PdoKind; 4] = [PdoKind::Rpdo(1), PdoKind::Rpdo(2), PdoKind::Tpdo(1), PdoKind::Tpdo(2)];

/// The definition of `index:sub`, or the abort code for a missing object or sub-index.
pub fn lookup(index: u16, sub: u8) -> Result<&'static SubDef, AbortCode> {
    let obj = OBJECTS.iter().find(|o| o.index == index).ok_or(AbortCode::NO_OBJECT)?;
    obj.subs.iter().find(|s| s.sub == sub).ok_or(AbortCode::NO_SUB_INDEX)
}

/// The bytes of a default for a node.
pub fn default_bytes(def: &SubDef, node_id: u8) -> Vec<u8> {
    let int = |v: i64| v.to_le_bytes()[..def.data_type.size().unwrap_or(8)].to_vec();
    match def.default {
        Int(v) => int(v),
        NodeIdPlus(base) => int(i64::from(base) + i64::from(node_id)),
        Text(t) => t.as_bytes().to_vec(),
    }
}

/// The values of the drive's objects, checked as CANopenNode checks them.
#[derive(Debug, Clone)]
pub struct DriveOd {
    node_id: u8,
    supported_modes: u32,
    values: BTreeMap<(u16, u8), Vec<u8>>,
}

impl DriveOd {
    /// Every object at its default for `node_id`.
    pub fn new(node_id: u8) -> Self {
        let mut od = Self { node_id, supported_modes: SUPPORTED_MODES, values: BTreeMap::new() };
        od.reset_range(0x0000..=0xFFFF);
        od
    }

    /// A drive that reports (and accepts) other modes in 0x6502, e.g. one without csv.
    pub fn with_supported_modes(mut self, modes: u32) -> Self {
        self.supported_modes = modes;
        self.values.insert((0x6502, 0), modes.to_le_bytes().to_vec());
        self
    }

    fn reset_range(&mut self, range: std::ops::RangeInclusive<u16>) {
        for obj in OBJECTS.iter().filter(|o| range.contains(&o.index)) {
            for sub in obj.subs {
                self.values.insert((obj.index, sub.sub), default_bytes(sub, self.node_id));
            }
        }
        if range.contains(&0x6502) {
            self.values.insert((0x6502, 0), self.supported_modes.to_le_bytes().to_vec());
        }
    }

    /// NMT reset communication: the communication profile area 0x1000..=0x1FFF to defaults.
    pub fn reset_communication(&mut self) {
        self.reset_range(0x1000..=0x1FFF);
    }

    /// NMT reset node: every object to its default.
    pub fn reset_node(&mut self) {
        self.reset_range(0x0000..=0xFFFF);
    }

    /// An integer object's value, sign-extended for signed types (0 for a missing one or a string).
    pub fn get(&self, index: u16, sub: u8) -> i64 {
        let (Ok(def), Some(bytes)) = (lookup(index, sub), self.values.get(&(index, sub))) else { return 0 };
        let raw = bytes.iter().take(8).rev().fold(0u64, |acc, b| (acc << 8) | u64::from(*b));
        match def.data_type.size() {
            Some(n) if def.data_type.is_signed() => crate::pdo::sign_extend(raw, (n * 8) as u8),
            _ => raw as i64,
        }
    }

    /// Stores an integer the drive itself produces (statusword, velocity actual, error code),
    /// truncated to the type, whatever the access.
    pub fn set(&mut self, index: u16, sub: u8, value: i64) {
        if let Ok(def) = lookup(index, sub) {
            let n = def.data_type.size().unwrap_or(0);
            self.values.insert((index, sub), value.to_le_bytes()[..n].to_vec());
        }
    }

    /// COB-ID (with its flag bits) and transmission type of a PDO.
    pub fn pdo_comm(&self, kind: PdoKind) -> Option<(u32, u8)> {
        let comm = kind.comm_index().ok()?;
        Some((self.get(comm, 1) as u32, self.get(comm, 2) as u8))
    }

    /// The mapped entries of a PDO.
    pub fn pdo_entries(&self, kind: PdoKind) -> Vec<MappingEntry> {
        let Ok(map) = kind.mapping_index() else { return Vec::new() };
        (1..=self.get(map, 0) as u8).map(|sub| MappingEntry::from_u32(self.get(map, sub) as u32)).collect()
    }

    fn pdo_of(index: u16) -> Option<(PdoKind, bool)> {
        PDOS.iter().find_map(|&k| {
            let (comm, map) = (k.comm_index().ok()?, k.mapping_index().ok()?);
            (index == comm || index == map).then_some((k, index == map))
        })
    }

    /// CiA 301 §7.5.2.35–38 and CANopenNode's rules for a write into a PDO parameter.
    fn check_pdo_write(&self, kind: PdoKind, is_mapping: bool, sub: u8, value: u32) -> Result<(), AbortCode> {
        let Some((cob, _)) = self.pdo_comm(kind) else { return Err(AbortCode::GENERAL) };
        let valid = cob & COB_ID_INVALID == 0;
        let rx = matches!(kind, PdoKind::Rpdo(_));
        if is_mapping {
            if valid {
                return Err(AbortCode::UNSUPPORTED_ACCESS);
            }
            let Ok(map) = kind.mapping_index() else { return Err(AbortCode::GENERAL) };
            if sub == 0 {
                if value > 8 {
                    return Err(AbortCode::VALUE_RANGE);
                }
                let bits: u32 = (1..=value as u8).map(|s| self.get(map, s) as u32 & 0xFF).sum();
                if (1..=value as u8).any(|s| self.get(map, s) == 0) {
                    return Err(AbortCode::NOT_MAPPABLE);
                }
                return if bits > 64 { Err(AbortCode::PDO_LENGTH_EXCEEDED) } else { Ok(()) };
            }
            if self.get(map, 0) != 0 {
                return Err(AbortCode::UNSUPPORTED_ACCESS);
            }
            if value == 0 {
                return Ok(());
            }
            let e = MappingEntry::from_u32(value);
            let def = lookup(e.index, e.sub).map_err(|_| AbortCode::NOT_MAPPABLE)?;
            // CiA 306: rww objects go into RPDOs; TPDOs carry what the drive produces.
            let direction_ok = if rx { def.access.writable() } else { def.access != Access::Rww };
            let size_ok = def.data_type.size().is_some_and(|n| n * 8 == usize::from(e.bits));
            return if def.pdo_mappable && direction_ok && size_ok { Ok(()) } else { Err(AbortCode::NOT_MAPPABLE) };
        }
        match sub {
            1 => {
                let id = value & 0x1FFF_FFFF;
                if value & COB_ID_EXTENDED != 0 || id > 0x7FF || (value & COB_ID_INVALID == 0 && restricted(id)) {
                    return Err(AbortCode::VALUE_RANGE);
                }
                // A valid PDO keeps its identifier: invalidate it first (CANopenNode).
                if valid && value & COB_ID_INVALID == 0 && id != cob & 0x7FF {
                    return Err(AbortCode::VALUE_RANGE);
                }
                Ok(())
            }
            // 241..=251 are reserved; 252/253 (RTR only) are not supported.
            2 if (241..=253).contains(&value) => Err(AbortCode::VALUE_RANGE),
            _ => Ok(()),
        }
    }

    /// The range and consistency checks of every writable object.
    fn check_value(&self, index: u16, sub: u8, value: i64) -> Result<(), AbortCode> {
        if let Some((kind, is_mapping)) = Self::pdo_of(index) {
            return self.check_pdo_write(kind, is_mapping, sub, value as u32);
        }
        let ok = match (index, sub) {
            // Bit 30 would make the drive a SYNC producer, bit 29 an extended frame.
            (0x1005, 0) => value as u32 & 0xE000_0000 == 0 && value as u32 <= 0x7FF,
            // Bits 24..31 of a consumer entry are reserved.
            (0x1016, 1) => value as u32 >> 24 == 0,
            (0x1029, 1) => (0..=2).contains(&value),
            (0x6007, 0) => (0..=3).contains(&value),
            (0x605A, 0) => (0..=8).contains(&value),
            (0x6060, 0) => {
                value == 0
                    || crate::cia402::supported_drive_modes_bit(value as i8)
                        .is_some_and(|b| self.supported_modes & b != 0)
            }
            _ => true,
        };
        if ok {
            Ok(())
        } else {
            Err(AbortCode::VALUE_RANGE)
        }
    }
}

/// CiA 301 §7.3.5 restricted COB-IDs: no PDO may use them.
fn restricted(id: u32) -> bool {
    matches!(id, 0x000..=0x07F | 0x101..=0x180 | 0x581..=0x5FF | 0x601..=0x67F | 0x6E0..=0x6FF | 0x701..=0x77F | 0x780..=0x7FF)
}

impl ObjectDictionary for DriveOd {
    fn read(&self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
        lookup(index, sub)?;
        self.values.get(&(index, sub)).cloned().ok_or(AbortCode::GENERAL)
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        let def = lookup(index, sub)?;
        if !def.access.writable() {
            return Err(AbortCode::READ_ONLY);
        }
        match def.data_type.size() {
            Some(n) if data.len() > n => return Err(AbortCode::LENGTH_TOO_HIGH),
            Some(n) if data.len() < n => return Err(AbortCode::LENGTH_TOO_LOW),
            _ => {}
        }
        let raw = data.iter().take(8).rev().fold(0u64, |acc, b| (acc << 8) | u64::from(*b));
        let value = match def.data_type.size() {
            Some(n) if def.data_type.is_signed() => crate::pdo::sign_extend(raw, (n * 8) as u8),
            _ => raw as i64,
        };
        self.check_value(index, sub, value)?;
        self.values.insert((index, sub), data.to_vec());
        Ok(())
    }
}

#[cfg(test)]
mod tests;
