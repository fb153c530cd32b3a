//! COB-IDs of the CiA 301 predefined connection set (§7.3.5) and node-id validation.

use ehps_protocol::CanFrame;

use crate::CanopenError;

/// NMT node control, from the NMT master to all nodes.
pub const NMT: u32 = 0x000;
/// SYNC (0x1005 default).
pub const SYNC: u32 = 0x080;
/// EMCY base: 0x080 + node-id.
pub const EMCY_BASE: u32 = 0x080;
/// TPDO1..4 bases: + node-id.
pub const TPDO_BASE: [u32; 4] = [0x180, 0x280, 0x380, 0x480];
/// RPDO1..4 bases: + node-id.
pub const RPDO_BASE: [u32; 4] = [0x200, 0x300, 0x400, 0x500];
/// SDO server → client (response) base: + node-id.
pub const SDO_TX_BASE: u32 = 0x580;
/// SDO client → server (request) base: + node-id.
pub const SDO_RX_BASE: u32 = 0x600;
/// NMT error control (heartbeat, boot-up) base: + node-id.
pub const HEARTBEAT_BASE: u32 = 0x700;

/// The frame's identifier as a `u32`, whichever integer width `CanFrame::id` returns.
pub fn cob_id(frame: &CanFrame) -> u32 {
    #[allow(clippy::useless_conversion)] // u16 → u32 today, u32 → u32 once the id widens
    u32::from(frame.id())
}

/// Checks a node-id against CiA 301's 1..=127 (0 is "all nodes" in NMT, 128..=255 are not ids).
pub fn validate_node_id(node_id: u8) -> Result<u8, CanopenError> {
    if (1..=127).contains(&node_id) {
        Ok(node_id)
    } else {
        Err(CanopenError::InvalidNodeId { node_id })
    }
}

/// EMCY COB-ID of a node.
pub fn emcy(node_id: u8) -> u32 {
    EMCY_BASE + u32::from(node_id)
}

/// TPDO `n` (1..=4) COB-ID of a node.
pub fn tpdo(n: u8, node_id: u8) -> Result<u32, CanopenError> {
    pdo_base(&TPDO_BASE, n).map(|b| b + u32::from(node_id))
}

/// RPDO `n` (1..=4) COB-ID of a node.
pub fn rpdo(n: u8, node_id: u8) -> Result<u32, CanopenError> {
    pdo_base(&RPDO_BASE, n).map(|b| b + u32::from(node_id))
}

fn pdo_base(bases: &[u32; 4], n: u8) -> Result<u32, CanopenError> {
    match n {
        1..=4 => Ok(bases[usize::from(n - 1)]),
        _ => Err(CanopenError::InvalidPdoNumber { number: n }),
    }
}

/// SDO response COB-ID (server → client) of a node.
pub fn sdo_tx(node_id: u8) -> u32 {
    SDO_TX_BASE + u32::from(node_id)
}

/// SDO request COB-ID (client → server) of a node.
pub fn sdo_rx(node_id: u8) -> u32 {
    SDO_RX_BASE + u32::from(node_id)
}

/// Heartbeat and boot-up COB-ID of a node.
pub fn heartbeat(node_id: u8) -> u32 {
    HEARTBEAT_BASE + u32::from(node_id)
}

/// Every COB-ID a node uses in the predefined connection set: EMCY, TPDO1..4, RPDO1..4, both SDO
/// channels and the heartbeat, ascending. A caller puts a node on a bus that also carries other
/// frames by checking this list against them: this project's 0x201, 0x701, 0x702 are node 1's
/// RPDO1 and nodes 1's and 2's heartbeats, its 0x0F0 is node 112's EMCY.
pub fn cob_ids_of_node(node_id: u8) -> Vec<u32> {
    let n = u32::from(node_id);
    let mut ids = vec![EMCY_BASE + n];
    ids.extend(TPDO_BASE.iter().zip(RPDO_BASE.iter()).flat_map(|(t, r)| [t + n, r + n]));
    ids.extend([SDO_TX_BASE + n, SDO_RX_BASE + n, HEARTBEAT_BASE + n]);
    ids.sort_unstable();
    ids
}

/// What a COB-ID of the predefined connection set is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Function {
    /// NMT node control.
    Nmt,
    /// SYNC.
    Sync,
    /// EMCY of a node.
    Emcy(u8),
    /// TPDO `n` of a node.
    Tpdo(u8, u8),
    /// RPDO `n` of a node.
    Rpdo(u8, u8),
    /// SDO response of a node.
    SdoTx(u8),
    /// SDO request to a node.
    SdoRx(u8),
    /// Heartbeat or boot-up of a node.
    Heartbeat(u8),
}

/// Classifies a COB-ID by the predefined connection set (`None` outside it, e.g. 0x7E5 LSS).
pub fn function_of(cob_id: u32) -> Option<Function> {
    let base = cob_id & 0x780;
    let node = (cob_id & 0x7F) as u8;
    if cob_id == NMT {
        return Some(Function::Nmt);
    }
    if cob_id == SYNC {
        return Some(Function::Sync);
    }
    if cob_id > 0x7FF || node == 0 {
        return None;
    }
    Some(match base {
        0x080 => Function::Emcy(node),
        0x180 | 0x280 | 0x380 | 0x480 => Function::Tpdo(((base - 0x180) / 0x100 + 1) as u8, node),
        0x200 | 0x300 | 0x400 | 0x500 => Function::Rpdo(((base - 0x200) / 0x100 + 1) as u8, node),
        0x580 => Function::SdoTx(node),
        0x600 => Function::SdoRx(node),
        0x700 => Function::Heartbeat(node),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_4_uses_these_ids() {
        assert_eq!(
            cob_ids_of_node(4),
            vec![0x084, 0x184, 0x204, 0x284, 0x304, 0x384, 0x404, 0x484, 0x504, 0x584, 0x604, 0x704]
        );
        assert_eq!((tpdo(1, 4).unwrap(), rpdo(4, 4).unwrap()), (0x184, 0x504));
        assert_eq!((emcy(4), sdo_tx(4), sdo_rx(4), heartbeat(4)), (0x084, 0x584, 0x604, 0x704));
        assert_eq!(tpdo(5, 4), Err(CanopenError::InvalidPdoNumber { number: 5 }));
        assert_eq!(rpdo(0, 4), Err(CanopenError::InvalidPdoNumber { number: 0 }));
    }

    #[test]
    fn the_projects_native_frames_collide_with_nodes_1_2_and_112() {
        let native = [0x080, 0x0F0, 0x100, 0x101, 0x200, 0x201, 0x202, 0x701, 0x702];
        let colliding: Vec<u8> =
            (1..=127).filter(|&n| cob_ids_of_node(n).iter().any(|id| native.contains(id))).collect();
        // 0x201/0x202 are RPDO1 of nodes 1/2, 0x701/0x702 their heartbeats, 0x0F0 (RigCommand)
        // is node 112's EMCY.
        assert_eq!(colliding, vec![1, 2, 112]);
    }

    #[test]
    fn node_ids_are_1_to_127() {
        assert_eq!(validate_node_id(0), Err(CanopenError::InvalidNodeId { node_id: 0 }));
        assert_eq!(validate_node_id(128), Err(CanopenError::InvalidNodeId { node_id: 128 }));
        assert_eq!(validate_node_id(127), Ok(127));
        assert_eq!(CanopenError::InvalidNodeId { node_id: 0 }.to_string(), "node-id 0 is outside 1..=127");
    }

    #[test]
    fn every_id_of_a_node_classifies_back_to_it() {
        for n in 1..=127u8 {
            for id in cob_ids_of_node(n) {
                let f = function_of(id).unwrap();
                let node = match f {
                    Function::Emcy(x) | Function::SdoTx(x) | Function::SdoRx(x) | Function::Heartbeat(x) => x,
                    Function::Tpdo(p, x) => {
                        assert_eq!(tpdo(p, x).unwrap(), id);
                        x
                    }
                    Function::Rpdo(p, x) => {
                        assert_eq!(rpdo(p, x).unwrap(), id);
                        x
                    }
                    Function::Nmt | Function::Sync => panic!("{id:#X}"),
                };
                assert_eq!(node, n, "{id:#X}");
            }
        }
        assert_eq!(function_of(0x000), Some(Function::Nmt));
        assert_eq!(function_of(0x080), Some(Function::Sync));
        assert_eq!(function_of(0x7E5), None, "LSS");
        assert_eq!(function_of(0x77F), Some(Function::Heartbeat(127)));
        assert_eq!(function_of(0x100), None);
        assert_eq!(function_of(0x680), None);
    }

    #[test]
    fn cob_id_reads_the_frame_id() {
        let f = CanFrame::new(0x704, &[0x05]).unwrap();
        assert_eq!(cob_id(&f), 0x704);
    }
}
