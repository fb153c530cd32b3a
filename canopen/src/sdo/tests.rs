//! Golden frames of CiA 301 §7.2.4.3 and the client against the server in process.

use std::collections::BTreeMap;

use ehps_protocol::CanFrame;
use proptest::prelude::*;

use super::*;
use crate::{cob, AbortedBy, CanopenError};

/// A dictionary of byte strings; `false` marks read-only entries.
#[derive(Default)]
struct MapOd(BTreeMap<(u16, u8), (Vec<u8>, bool)>);

impl ObjectDictionary for MapOd {
    fn read(&self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
        self.0.get(&(index, sub)).map(|(v, _)| v.clone()).ok_or(AbortCode::NO_OBJECT)
    }
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        match self.0.get_mut(&(index, sub)) {
            None => Err(AbortCode::NO_OBJECT),
            Some((_, false)) => Err(AbortCode::READ_ONLY),
            Some((v, true)) => {
                *v = data.to_vec();
                Ok(())
            }
        }
    }
}

fn od() -> MapOd {
    let mut od = MapOd::default();
    od.0.insert((0x1000, 0), (0x0002_0192u32.to_le_bytes().to_vec(), false));
    od.0.insert((0x1008, 0), (b"ehps emulated CiA 402 drive".to_vec(), false));
    od.0.insert((0x6060, 0), (vec![0], true));
    od.0.insert((0x2000, 0), (Vec::new(), true));
    od
}

fn bytes(frames: &[CanFrame]) -> Vec<(u32, Vec<u8>)> {
    frames.iter().map(|f| (cob::cob_id(f), f.data().to_vec())).collect()
}

/// Runs client requests through the server until the transfer ends; returns the result and every
/// frame exchanged.
fn exchange(
    client: &mut SdoClient,
    server: &mut SdoServer,
    od: &mut MapOd,
    first: Vec<CanFrame>,
) -> (SdoResult, Vec<CanFrame>) {
    let mut log = first.clone();
    let mut requests = first;
    for _ in 0..100_000 {
        let mut responses = Vec::new();
        for r in &requests {
            server.on_frame(od, r, &mut responses);
        }
        log.extend(responses.iter().copied());
        requests.clear();
        for r in &responses {
            if let Some(result) = client.on_frame(r, 0, &mut requests) {
                log.extend(requests.iter().copied());
                return (result, log);
            }
        }
        log.extend(requests.iter().copied());
    }
    panic!("transfer did not end");
}

#[test]
fn golden_expedited_download_and_upload() {
    let mut c = SdoClient::new(4, 500_000).unwrap();
    let mut out = Vec::new();
    c.download(0x6060, 0, vec![3], 0, &mut out).unwrap();
    assert_eq!(bytes(&out), vec![(0x604, vec![0x2F, 0x60, 0x60, 0x00, 0x03, 0x00, 0x00, 0x00])]);
    let resp = CanFrame::new(0x584, &[0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0]).unwrap();
    assert_eq!(c.on_frame(&resp, 1, &mut out), Some(Ok(SdoOutcome::Downloaded { index: 0x6060, sub: 0 })));

    out.clear();
    c.upload(0x1000, 0, 0, &mut out).unwrap();
    assert_eq!(bytes(&out), vec![(0x604, vec![0x40, 0x00, 0x10, 0x00, 0x00, 0x00, 0x00, 0x00])]);
    let mut server = SdoServer::new(4);
    let mut od = od();
    let mut resp = Vec::new();
    server.on_frame(&mut od, &out[0], &mut resp);
    assert_eq!(bytes(&resp), vec![(0x584, vec![0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00])]);
    assert_eq!(
        c.on_frame(&resp[0], 1, &mut out),
        Some(Ok(SdoOutcome::Uploaded { index: 0x1000, sub: 0, data: vec![0x92, 0x01, 0x02, 0x00] }))
    );

    out.clear();
    c.download(0x1017, 0, 100u16.to_le_bytes().to_vec(), 0, &mut out).unwrap();
    assert_eq!(out[0].data(), &[0x2B, 0x17, 0x10, 0x00, 0x64, 0x00, 0x00, 0x00]);
    c.abort(AbortCode::GENERAL, &mut out);
    out.clear();
    c.download(0x1016, 1, 0x0064_012Cu32.to_le_bytes().to_vec(), 0, &mut out).unwrap();
    assert_eq!(out[0].data(), &[0x23, 0x16, 0x10, 0x01, 0x2C, 0x01, 0x64, 0x00]);
}

#[test]
fn golden_segmented_upload_of_a_string() {
    let (mut c, mut s, mut od) = (SdoClient::new(4, 500_000).unwrap(), SdoServer::new(4), od());
    let mut first = Vec::new();
    c.upload(0x1008, 0, 0, &mut first).unwrap();
    let (result, log) = exchange(&mut c, &mut s, &mut od, first);
    assert_eq!(
        result,
        Ok(SdoOutcome::Uploaded { index: 0x1008, sub: 0, data: b"ehps emulated CiA 402 drive".to_vec() })
    );
    let b = bytes(&log);
    // 27 bytes: initiate with size 0x1B, then segments of 7, 7, 7 and 6 bytes (n = 1, c = 1).
    assert_eq!(b[0], (0x604, vec![0x40, 0x08, 0x10, 0x00, 0, 0, 0, 0]));
    assert_eq!(b[1], (0x584, vec![0x41, 0x08, 0x10, 0x00, 0x1B, 0, 0, 0]));
    assert_eq!(b[2], (0x604, vec![0x60, 0, 0, 0, 0, 0, 0, 0]));
    assert_eq!(b[3], (0x584, [&[0x00u8][..], b"ehps em"].concat()));
    assert_eq!(b[4], (0x604, vec![0x70, 0, 0, 0, 0, 0, 0, 0]));
    assert_eq!(b[5], (0x584, [&[0x10u8][..], b"ulated "].concat()));
    assert_eq!(b[7], (0x584, [&[0x00u8][..], b"CiA 402"].concat()));
    assert_eq!(b[9], (0x584, [&[0x13u8][..], b" drive", &[0]].concat()));
    assert_eq!(b.len(), 10);
}

/// A server that answers "segmented, size not indicated" and then never sets the last bit: the
/// client aborts once more than the server's own bound has come, instead of buffering for ever.
#[test]
fn an_endless_upload_without_a_size_is_aborted_at_the_bound() {
    let mut c = SdoClient::new(4, 500_000).unwrap();
    let mut out = Vec::new();
    c.upload(0x1008, 0, 0, &mut out).unwrap();
    let reply = |data: [u8; 8]| CanFrame::new(0x584, &data).unwrap();
    out.clear();
    assert_eq!(c.on_frame(&reply([0x40, 0x08, 0x10, 0x00, 0, 0, 0, 0]), 0, &mut out), None);
    let mut toggle = 0u8;
    for segment in 0.. {
        out.clear();
        match c.on_frame(&reply([toggle, 1, 2, 3, 4, 5, 6, 7]), 0, &mut out) {
            None => toggle ^= 0x10,
            Some(result) => {
                assert!(matches!(result, Err(CanopenError::SdoAborted { .. })), "{result:?}");
                let received = (segment + 1) * 7;
                assert!(received > MAX_SEGMENTED_BYTES && received <= MAX_SEGMENTED_BYTES + 7, "{received}");
                // the abort went to the server
                assert_eq!(out.len(), 1);
                assert_eq!(out[0].data()[0], 0x80);
                break;
            }
        }
    }
    // a size above the bound is refused at once
    let mut c = SdoClient::new(4, 500_000).unwrap();
    c.upload(0x1008, 0, 0, &mut out).unwrap();
    let big = (MAX_SEGMENTED_BYTES as u32 + 1).to_le_bytes();
    let result = c.on_frame(&reply([0x41, 0x08, 0x10, 0x00, big[0], big[1], big[2], big[3]]), 0, &mut out);
    assert!(matches!(result, Some(Err(CanopenError::SdoAborted { .. }))), "{result:?}");
}

#[test]
fn golden_segmented_download() {
    let (mut c, mut s, mut od) = (SdoClient::new(4, 500_000).unwrap(), SdoServer::new(4), od());
    let data = b"0123456789".to_vec();
    let mut first = Vec::new();
    c.download(0x2000, 0, data.clone(), 0, &mut first).unwrap();
    let (result, log) = exchange(&mut c, &mut s, &mut od, first);
    assert_eq!(result, Ok(SdoOutcome::Downloaded { index: 0x2000, sub: 0 }));
    let b = bytes(&log);
    assert_eq!(b[0], (0x604, vec![0x21, 0x00, 0x20, 0x00, 0x0A, 0, 0, 0]));
    assert_eq!(b[1], (0x584, vec![0x60, 0x00, 0x20, 0x00, 0, 0, 0, 0]));
    assert_eq!(b[2], (0x604, [&[0x00u8][..], b"0123456"].concat()));
    assert_eq!(b[3], (0x584, vec![0x20, 0, 0, 0, 0, 0, 0, 0]));
    assert_eq!(b[4], (0x604, [&[0x19u8][..], b"789", &[0, 0, 0, 0]].concat())); // t = 1, n = 4, c = 1
    assert_eq!(b[5], (0x584, vec![0x30, 0, 0, 0, 0, 0, 0, 0]));
    assert_eq!(od.0[&(0x2000, 0)].0, data);
}

#[test]
fn server_aborts_carry_the_object_and_code() {
    let (mut c, mut s, mut od) = (SdoClient::new(4, 500_000).unwrap(), SdoServer::new(4), od());
    let mut first = Vec::new();
    c.download(0x1000, 0, vec![1, 2, 3, 4], 0, &mut first).unwrap();
    let (result, log) = exchange(&mut c, &mut s, &mut od, first);
    assert_eq!(bytes(&log)[1], (0x584, vec![0x80, 0x00, 0x10, 0x00, 0x02, 0x00, 0x01, 0x06]));
    let e = result.unwrap_err();
    assert_eq!(
        e,
        CanopenError::SdoAborted { node: 4, index: 0x1000, sub: 0, code: AbortCode::READ_ONLY, by: AbortedBy::Server }
    );
    assert_eq!(
        e.to_string(),
        "SDO 0x1000:00 on node 4 aborted by the server: 0x06010002 attempt to write a read only object"
    );
    let mut first = Vec::new();
    c.upload(0x1234, 5, 0, &mut first).unwrap();
    let (result, _) = exchange(&mut c, &mut s, &mut od, first);
    assert!(result.unwrap_err().to_string().ends_with("0x06020000 object does not exist in the object dictionary"));
}

#[test]
fn timeout_sends_abort_05040000_and_reports_it() {
    let mut c = SdoClient::new(4, 500_000).unwrap();
    let mut out = Vec::new();
    c.upload(0x6061, 0, 1_000, &mut out).unwrap();
    out.clear();
    assert_eq!(c.poll(500_999, &mut out), None);
    let result = c.poll(501_000, &mut out);
    assert_eq!(bytes(&out), vec![(0x604, vec![0x80, 0x61, 0x60, 0x00, 0x00, 0x00, 0x04, 0x05])]);
    assert_eq!(
        result,
        Some(Err(CanopenError::SdoAborted {
            node: 4,
            index: 0x6061,
            sub: 0,
            code: AbortCode::TIMEOUT,
            by: AbortedBy::Client
        }))
    );
    assert_eq!(c.busy(), None, "a new transfer can start");
}

#[test]
fn one_transfer_at_a_time() {
    let mut c = SdoClient::new(4, 500_000).unwrap();
    let mut out = Vec::new();
    c.upload(0x6041, 0, 0, &mut out).unwrap();
    let e = c.download(0x6040, 0, vec![6, 0], 0, &mut out).unwrap_err();
    assert_eq!(e.to_string(), "SDO 0x6040:00 on node 4 refused: 0x6041:00 is in progress");
    assert_eq!(out.len(), 1);
    assert!(SdoClient::new(0, 1).is_err());
}

#[test]
fn toggle_errors_abort_on_both_sides() {
    // The server sends a first upload segment with t = 1: the client aborts 0x05030000.
    let mut c = SdoClient::new(4, 500_000).unwrap();
    let mut out = Vec::new();
    c.upload(0x1008, 0, 0, &mut out).unwrap();
    c.on_frame(&CanFrame::new(0x584, &[0x41, 0x08, 0x10, 0x00, 20, 0, 0, 0]).unwrap(), 0, &mut out);
    out.clear();
    let r = c.on_frame(&CanFrame::new(0x584, &[0x10, 1, 2, 3, 4, 5, 6, 7]).unwrap(), 0, &mut out);
    assert!(matches!(r, Some(Err(CanopenError::SdoAborted { code: AbortCode::TOGGLE_NOT_ALTERNATED, .. }))));
    assert_eq!(out[0].data(), &[0x80, 0x08, 0x10, 0x00, 0x00, 0x00, 0x03, 0x05]);

    // The client repeats t = 0 on its second upload segment: the server aborts.
    let (mut s, mut od) = (SdoServer::new(4), od());
    let mut resp = Vec::new();
    s.on_frame(&mut od, &CanFrame::new(0x604, &[0x40, 0x08, 0x10, 0, 0, 0, 0, 0]).unwrap(), &mut resp);
    s.on_frame(&mut od, &CanFrame::new(0x604, &[0x60, 0, 0, 0, 0, 0, 0, 0]).unwrap(), &mut resp);
    s.on_frame(&mut od, &CanFrame::new(0x604, &[0x60, 0, 0, 0, 0, 0, 0, 0]).unwrap(), &mut resp);
    assert_eq!(resp[2].data(), &[0x80, 0x08, 0x10, 0x00, 0x00, 0x00, 0x03, 0x05]);
}

#[test]
fn the_server_refuses_block_transfers_and_stray_segments() {
    let (mut s, mut od) = (SdoServer::new(4), od());
    let mut resp = Vec::new();
    s.on_frame(&mut od, &CanFrame::new(0x604, &[0xA0, 0x08, 0x10, 0, 0, 0, 0, 0]).unwrap(), &mut resp);
    assert_eq!(resp[0].data(), &[0x80, 0x08, 0x10, 0x00, 0x01, 0x00, 0x04, 0x05]);
    s.on_frame(&mut od, &CanFrame::new(0x604, &[0x00, 1, 2, 3, 4, 5, 6, 7]).unwrap(), &mut resp);
    assert_eq!(resp[1].data(), &[0x80, 0, 0, 0, 0x01, 0x00, 0x04, 0x05]);
    s.on_frame(&mut od, &CanFrame::new(0x604, &[0x40, 0x00, 0x10]).unwrap(), &mut resp);
    s.on_frame(&mut od, &CanFrame::new(0x605, &[0x40, 0x00, 0x10, 0, 0, 0, 0, 0]).unwrap(), &mut resp);
    assert_eq!(resp.len(), 2, "short frames and other nodes' requests are ignored");
}

#[test]
fn a_client_that_loses_a_response_aborts_and_the_next_transfer_works() {
    let (mut c, mut s, mut od) = (SdoClient::new(4, 1_000).unwrap(), SdoServer::new(4), od());
    let mut out = Vec::new();
    c.upload(0x1008, 0, 0, &mut out).unwrap();
    out.clear(); // the request is lost
    assert!(matches!(c.poll(1_000, &mut out), Some(Err(_))));
    let mut first = Vec::new();
    c.upload(0x1000, 0, 2_000, &mut first).unwrap();
    let (result, _) = exchange(&mut c, &mut s, &mut od, [out, first].concat());
    assert_eq!(result, Ok(SdoOutcome::Uploaded { index: 0x1000, sub: 0, data: vec![0x92, 1, 2, 0] }));
}

proptest! {
    #[test]
    fn any_value_round_trips_through_client_and_server(data in proptest::collection::vec(any::<u8>(), 0..200), index in 0x2000u16..0x2100, sub in any::<u8>()) {
        let (mut c, mut s) = (SdoClient::new(4, 500_000).unwrap(), SdoServer::new(4));
        let mut od = MapOd::default();
        od.0.insert((index, sub), (Vec::new(), true));
        let mut first = Vec::new();
        c.download(index, sub, data.clone(), 0, &mut first).unwrap();
        let (down, log) = exchange(&mut c, &mut s, &mut od, first);
        prop_assert_eq!(down, Ok(SdoOutcome::Downloaded { index, sub }));
        prop_assert!(log.iter().all(|f| f.len() == 8));
        let mut first = Vec::new();
        c.upload(index, sub, 0, &mut first).unwrap();
        let (up, _) = exchange(&mut c, &mut s, &mut od, first);
        prop_assert_eq!(up, Ok(SdoOutcome::Uploaded { index, sub, data }));
    }
}
