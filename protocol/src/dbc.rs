//! Generates the DBC file from the catalogue in [`crate::spec`]. `protocol/ehps.dbc` is this
//! function's output, checked in; a test fails when the two differ.

use std::fmt::Write;

use crate::signal::RawKind;
use crate::spec::MessageKind;

/// The nodes of the bus, as in the DBC's `BU_` line.
pub const NODES: [&str; 4] = ["Plant", "Controller", "Gateway", "Operator"];

/// The DBC text for the default identifiers.
pub fn generate() -> String {
    let mut out = String::new();
    // `writeln!` into a String cannot fail; the results are ignored on purpose.
    let _ = writeln!(out, "VERSION \"ehps-hil {}\"\n", env!("CARGO_PKG_VERSION"));
    out.push_str("NS_ :\n\tCM_\n\tBA_DEF_\n\tBA_\n\tVAL_\n\tBA_DEF_DEF_\n\tSIG_VALTYPE_\n\nBS_:\n\n");
    let _ = writeln!(out, "BU_: {}\n", NODES.join(" "));
    for kind in MessageKind::ALL {
        let m = kind.spec();
        let _ = writeln!(out, "BO_ {} {}: {} {}", m.default_id, m.name, m.dlc, m.sender);
        for s in m.signals {
            let sign = if s.kind == RawKind::Signed { '-' } else { '+' };
            let _ = writeln!(
                out,
                " SG_ {} : {}|{}@1{} ({},{}) [{}|{}] \"{}\" {}",
                s.name,
                s.start_bit,
                s.length,
                sign,
                s.factor,
                s.offset,
                s.min,
                s.max,
                s.unit,
                m.receivers.join(",")
            );
        }
        out.push('\n');
    }
    out.push('\n');
    for kind in MessageKind::ALL {
        let m = kind.spec();
        let _ = writeln!(out, "CM_ BO_ {} \"{}\";", m.default_id, m.comment);
        for s in m.signals {
            let _ = writeln!(out, "CM_ SG_ {} {} \"{}\";", m.default_id, s.name, s.comment);
        }
    }
    out.push_str("BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;\n");
    out.push_str("BA_DEF_ BO_ \"E2EDataIDList\" STRING ;\n");
    out.push_str("BA_DEF_DEF_ \"GenMsgCycleTime\" 0;\n");
    out.push_str("BA_DEF_DEF_ \"E2EDataIDList\" \"\";\n");
    for kind in MessageKind::ALL {
        let m = kind.spec();
        let _ = writeln!(out, "BA_ \"GenMsgCycleTime\" BO_ {} {};", m.default_id, m.cycle_time_ms);
    }
    // AUTOSAR E2E profile 2's DataIDList of each protected message, DataIDList[0] first, as 16
    // two-digit hex numbers
    for kind in MessageKind::ALL {
        let m = kind.spec();
        if let Some(list) = m.e2e_data_id_list {
            let hex: Vec<String> = list.iter().map(|b| format!("{b:02X}")).collect();
            let _ = writeln!(out, "BA_ \"E2EDataIDList\" BO_ {} \"{}\";", m.default_id, hex.join(" "));
        }
    }
    for kind in MessageKind::ALL {
        let m = kind.spec();
        for s in m.signals.iter().filter(|s| !s.values.is_empty()) {
            let _ = write!(out, "VAL_ {} {}", m.default_id, s.name);
            for (raw, label) in s.values {
                let _ = write!(out, " {raw} \"{label}\"");
            }
            out.push_str(" ;\n");
        }
    }
    for kind in MessageKind::ALL {
        let m = kind.spec();
        for s in m.signals.iter().filter(|s| s.kind == RawKind::Float32) {
            let _ = writeln!(out, "SIG_VALTYPE_ {} {} : 1;", m.default_id, s.name);
        }
    }
    out
}
