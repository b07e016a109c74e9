//! Link layer → IPv4 → UDP, with bounds checked at every step.

/// A pcap link type (LINKTYPE_* value).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkType(pub u16);

impl LinkType {
    /// BSD loopback (4-byte address family).
    pub const NULL: Self = Self(0);
    /// Ethernet II, with 802.1Q VLAN tags.
    pub const ETHERNET: Self = Self(1);
    /// Raw IP, no link header.
    pub const RAW: Self = Self(101);
    /// Linux cooked capture v1 (`any` interface).
    pub const LINUX_SLL: Self = Self(113);
    /// Raw IPv4.
    pub const IPV4: Self = Self(228);
    /// Linux cooked capture v2.
    pub const LINUX_SLL2: Self = Self(276);
}

/// A UDP datagram found in a captured frame, borrowing its payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UdpDatagram<'a> {
    /// Source IPv4 address.
    pub src_ip: [u8; 4],
    /// Destination IPv4 address.
    pub dst_ip: [u8; 4],
    /// Source UDP port.
    pub src_port: u16,
    /// Destination UDP port (2368 data, 8308 position, by Velodyne default).
    pub dst_port: u16,
    /// The UDP payload.
    pub payload: &'a [u8],
}

fn be16(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_be_bytes([*b.get(at)?, *b.get(at + 1)?]))
}

/// The UDP datagram in a captured frame, if it holds an unfragmented IPv4/UDP packet.
pub fn udp_datagram(link: LinkType, frame: &[u8]) -> Option<UdpDatagram<'_>> {
    let ip = match link {
        LinkType::ETHERNET => {
            let mut at = 12;
            let mut ethertype = be16(frame, at)?;
            // 802.1Q / 802.1ad / QinQ tags, possibly stacked.
            while matches!(ethertype, 0x8100 | 0x88a8 | 0x9100) {
                at += 4;
                ethertype = be16(frame, at)?;
            }
            if ethertype != 0x0800 {
                return None;
            }
            frame.get(at + 2..)?
        }
        LinkType::RAW | LinkType::IPV4 => frame,
        LinkType::LINUX_SLL => {
            if be16(frame, 14)? != 0x0800 {
                return None;
            }
            frame.get(16..)?
        }
        LinkType::LINUX_SLL2 => {
            if be16(frame, 0)? != 0x0800 {
                return None;
            }
            frame.get(20..)?
        }
        LinkType::NULL => {
            let family = u32::from_le_bytes(frame.get(0..4)?.try_into().ok()?);
            if family != 2 && family.swap_bytes() != 2 {
                return None;
            }
            frame.get(4..)?
        }
        _ => return None,
    };
    if ip.first()? >> 4 != 4 {
        return None;
    }
    let ihl = usize::from(ip[0] & 0x0f) * 4;
    if ihl < 20 || ip.get(9)? != &17 {
        return None;
    }
    let flags_frag = be16(ip, 6)?;
    if flags_frag & 0x3fff != 0 {
        return None; // a fragment: Velodyne packets are never fragmented
    }
    let total = usize::from(be16(ip, 2)?).min(ip.len());
    let udp = ip.get(ihl..total)?;
    let udp_len = usize::from(be16(udp, 4)?);
    if udp_len < 8 {
        return None;
    }
    let payload = udp.get(8..udp_len.min(udp.len()))?;
    Some(UdpDatagram {
        src_ip: ip.get(12..16)?.try_into().ok()?,
        dst_ip: ip.get(16..20)?.try_into().ok()?,
        src_port: be16(udp, 0)?,
        dst_port: be16(udp, 2)?,
        payload,
    })
}

/// Wraps a UDP payload in Ethernet/IPv4/UDP headers (for the pcap writer and tests).
pub fn ethernet_udp_frame(
    src_ip: [u8; 4],
    dst_ip: [u8; 4],
    src_port: u16,
    dst_port: u16,
    payload: &[u8],
) -> Vec<u8> {
    let mut f = Vec::with_capacity(42 + payload.len());
    f.extend_from_slice(&[0xff; 6]); // broadcast, as Velodyne sensors send
    f.extend_from_slice(&[0x60, 0x76, 0x88, 0x00, 0x00, 0x01]);
    f.extend_from_slice(&0x0800u16.to_be_bytes());
    let total = (20 + 8 + payload.len()) as u16;
    let mut ip = [0u8; 20];
    ip[0] = 0x45;
    ip[2..4].copy_from_slice(&total.to_be_bytes());
    ip[6] = 0x40; // don't fragment
    ip[8] = 64;
    ip[9] = 17;
    ip[12..16].copy_from_slice(&src_ip);
    ip[16..20].copy_from_slice(&dst_ip);
    let mut sum: u32 = ip
        .chunks(2)
        .map(|c| u32::from(u16::from_be_bytes([c[0], c[1]])))
        .sum();
    while sum > 0xffff {
        sum = (sum & 0xffff) + (sum >> 16);
    }
    ip[10..12].copy_from_slice(&(!(sum as u16)).to_be_bytes());
    f.extend_from_slice(&ip);
    f.extend_from_slice(&src_port.to_be_bytes());
    f.extend_from_slice(&dst_port.to_be_bytes());
    f.extend_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
    f.extend_from_slice(&[0, 0]); // no UDP checksum (allowed over IPv4)
    f.extend_from_slice(payload);
    f
}
