//! Just enough OMG CDR (the ROS 2 serialisation) for the messages tiepoint reads: a cursor
//! that aligns each primitive to its size, counted from the end of the 4-byte
//! encapsulation header, in the byte order the header names.

/// A message that ends early or says something impossible.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the {message} message is damaged: {what} at byte {at}")]
pub struct CdrError {
    /// The message type.
    pub message: &'static str,
    /// What was being read.
    pub what: String,
    /// Byte offset in the serialised message.
    pub at: usize,
}

/// Reads CDR primitives in order.
pub struct Cdr<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
    message: &'static str,
}

impl<'a> Cdr<'a> {
    /// A reader over a serialised message (encapsulation header included).
    pub fn new(data: &'a [u8], message: &'static str) -> Result<Self, CdrError> {
        let err = |what: &str| CdrError {
            message,
            what: what.into(),
            at: 0,
        };
        if data.len() < 4 {
            return Err(err("no encapsulation header"));
        }
        // 0x0000/0x0001: CDR big/little endian; 0x0002/0x0003: PL_CDR (not used by ROS 2
        // messages); XCDR2 (0x0006–0x000b) has the same primitive layout for plain structs
        // but aligns 8-byte values to 4.
        let little = match data[1] {
            0 => false,
            1 => true,
            _ => return Err(err("an encapsulation other than plain CDR")),
        };
        Ok(Self {
            data: &data[4..],
            pos: 0,
            little,
            message,
        })
    }

    fn fail(&self, what: &str) -> CdrError {
        CdrError {
            message: self.message,
            what: what.into(),
            at: self.pos + 4,
        }
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], CdrError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| self.fail(&format!("the message ends inside {what}")))?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn align(&mut self, n: usize) {
        self.pos = self.pos.div_ceil(n) * n;
    }

    fn fixed<const N: usize>(&mut self, what: &str) -> Result<[u8; N], CdrError> {
        self.align(N);
        let b = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(b);
        if self.little != cfg!(target_endian = "little") {
            a.reverse();
        }
        Ok(a)
    }

    /// A u8 (also a bool or a char).
    pub fn u8(&mut self, what: &str) -> Result<u8, CdrError> {
        Ok(self.take(1, what)?[0])
    }

    /// A u32.
    pub fn u32(&mut self, what: &str) -> Result<u32, CdrError> {
        Ok(u32::from_ne_bytes(self.fixed(what)?))
    }

    /// An i32.
    pub fn i32(&mut self, what: &str) -> Result<i32, CdrError> {
        Ok(i32::from_ne_bytes(self.fixed(what)?))
    }

    /// `n` raw bytes (a `uint8[n]` array).
    pub fn bytes(&mut self, n: usize, what: &str) -> Result<&'a [u8], CdrError> {
        self.take(n, what)
    }

    /// A sequence length, checked against the bytes left (each element at least
    /// `min_element_bytes`), so that a damaged length cannot ask for gigabytes.
    pub fn sequence(&mut self, min_element_bytes: usize, what: &str) -> Result<usize, CdrError> {
        let n = self.u32(what)? as usize;
        if n.saturating_mul(min_element_bytes.max(1))
            > self.data.len() - self.pos.min(self.data.len())
        {
            return Err(self.fail(&format!(
                "{what} claims {n} elements, more than the message holds"
            )));
        }
        Ok(n)
    }

    /// A `uint8[]` sequence.
    pub fn byte_sequence(&mut self, what: &str) -> Result<&'a [u8], CdrError> {
        let n = self.sequence(1, what)?;
        self.take(n, what)
    }

    /// A string (length with its NUL, then the bytes).
    pub fn string(&mut self, what: &str) -> Result<String, CdrError> {
        let b = self.byte_sequence(what)?;
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        Ok(String::from_utf8_lossy(b).into_owned())
    }

    /// A `builtin_interfaces/Time` as ns since the Unix epoch.
    pub fn time_ns(&mut self, what: &str) -> Result<i64, CdrError> {
        let sec = self.i32(what)?;
        let nsec = self.u32(what)?;
        Ok(i64::from(sec) * 1_000_000_000 + i64::from(nsec))
    }

    /// A `std_msgs/Header`: its stamp (ns) and frame id.
    pub fn header(&mut self) -> Result<(i64, String), CdrError> {
        let stamp = self.time_ns("the header's stamp")?;
        let frame = self.string("the header's frame id")?;
        Ok((stamp, frame))
    }
}

/// The largest UDP payload over IPv4.
const MAX_UDP_PAYLOAD: usize = 65_507;

/// One sensor packet from a packet-scan message: its stamp and UDP payload.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScanPacket<'a> {
    /// The packet's stamp, ns since the Unix epoch (the driver's receive time).
    pub stamp_ns: i64,
    /// The UDP payload.
    pub data: &'a [u8],
}

/// The packets of a `pandar_msgs/msg/PandarScan` (each `uint8[1500] data` with its `size`)
/// or a `velodyne_msgs/msg/VelodyneScan` (`uint8[1206] data`).
pub fn scan_packets<'a>(
    kind: PacketMessage,
    data: &'a [u8],
) -> Result<Vec<ScanPacket<'a>>, CdrError> {
    let mut c = Cdr::new(data, kind.type_name())?;
    if kind == PacketMessage::Ouster {
        // `uint8[] buf`, no header: the bag's receive time stamps it (stamp 0 here).
        let buf = c.byte_sequence("the packet")?;
        if buf.len() > MAX_UDP_PAYLOAD {
            return Err(c.fail(&format!(
                "a packet of {} bytes, more than a UDP datagram holds",
                buf.len()
            )));
        }
        return Ok(vec![ScanPacket {
            stamp_ns: 0,
            data: buf,
        }]);
    }
    c.header()?;
    let fixed = kind.fixed_bytes();
    let n = c.sequence(8 + fixed, "the packet list")?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let stamp_ns = c.time_ns("a packet's stamp")?;
        let bytes = c.bytes(fixed, "a packet's data")?;
        let size = match kind {
            PacketMessage::Pandar => c.u32("a packet's size")? as usize,
            PacketMessage::Velodyne | PacketMessage::Ouster => fixed,
        };
        if size > fixed {
            return Err(c.fail(&format!("a packet says it has {size} bytes of {fixed}")));
        }
        out.push(ScanPacket {
            stamp_ns,
            data: &bytes[..size],
        });
    }
    Ok(out)
}

/// Message types that carry sensor packets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum PacketMessage {
    /// `pandar_msgs/msg/PandarScan`: Hesai packets.
    Pandar,
    /// `velodyne_msgs/msg/VelodyneScan`: Velodyne packets.
    Velodyne,
    /// `ouster_sensor_msgs/msg/PacketMsg` (ouster-ros): one Ouster packet per message.
    Ouster,
}

impl PacketMessage {
    /// The ROS 2 type name.
    pub fn type_name(&self) -> &'static str {
        match self {
            PacketMessage::Pandar => "pandar_msgs/msg/PandarScan",
            PacketMessage::Velodyne => "velodyne_msgs/msg/VelodyneScan",
            PacketMessage::Ouster => "ouster_sensor_msgs/msg/PacketMsg",
        }
    }

    fn fixed_bytes(&self) -> usize {
        match self {
            PacketMessage::Pandar => 1500,
            PacketMessage::Velodyne => 1206,
            PacketMessage::Ouster => 0,
        }
    }
}

/// A `std_msgs/msg/String`'s text (ouster-ros publishes the sensor's metadata JSON so).
pub fn string_message(data: &[u8]) -> Result<String, CdrError> {
    Cdr::new(data, "std_msgs/msg/String")?.string("the text")
}

/// A `sensor_msgs/msg/PointField`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PointField {
    /// Field name ("x", "intensity", "ring", "t", "time", …).
    pub name: String,
    /// Byte offset within a point.
    pub offset: u32,
    /// 1 INT8, 2 UINT8, 3 INT16, 4 UINT16, 5 INT32, 6 UINT32, 7 FLOAT32, 8 FLOAT64.
    pub datatype: u8,
    /// Elements.
    pub count: u32,
}

/// A `sensor_msgs/msg/PointCloud2`, its data borrowed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PointCloud2<'a> {
    /// Header stamp, ns.
    pub stamp_ns: i64,
    /// Header frame id.
    pub frame_id: String,
    /// Rows.
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// The point layout.
    pub fields: Vec<PointField>,
    /// Whether the data are big-endian.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// The points.
    pub data: &'a [u8],
}

/// Parses a `sensor_msgs/msg/PointCloud2`, checking that its data hold its points.
pub fn point_cloud2(data: &[u8]) -> Result<PointCloud2<'_>, CdrError> {
    let mut c = Cdr::new(data, "sensor_msgs/msg/PointCloud2")?;
    let (stamp_ns, frame_id) = c.header()?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let n = c.sequence(13, "the field list")?;
    let mut fields = Vec::with_capacity(n);
    for _ in 0..n {
        let name = c.string("a field's name")?;
        let offset = c.u32("a field's offset")?;
        let datatype = c.u8("a field's type")?;
        let count = c.u32("a field's count")?;
        fields.push(PointField {
            name,
            offset,
            datatype,
            count,
        });
    }
    let is_bigendian = c.u8("is_bigendian")? != 0;
    let point_step = c.u32("point_step")?;
    let row_step = c.u32("row_step")?;
    let bytes = c.byte_sequence("the point data")?;
    let points = u64::from(height) * u64::from(width);
    // Every point needs bytes of its own: a zero point step with points, or rows longer
    // than the data, would claim points the message does not hold.
    if (points > 0 && point_step == 0)
        || u64::from(row_step) < u64::from(width) * u64::from(point_step)
        || (bytes.len() as u64) < u64::from(height) * u64::from(row_step)
        || (bytes.len() as u64) < points.saturating_mul(u64::from(point_step))
    {
        return Err(c.fail(&format!(
            "{points} points of {point_step} bytes need more than the {} bytes of data",
            bytes.len()
        )));
    }
    for f in &fields {
        let size = field_size(f.datatype).ok_or_else(|| {
            c.fail(&format!(
                "field {} has the unknown type {}",
                f.name, f.datatype
            ))
        })?;
        if u64::from(f.offset) + u64::from(size) * u64::from(f.count.max(1)) > u64::from(point_step)
        {
            return Err(c.fail(&format!(
                "field {} lies past the point's {point_step} bytes",
                f.name
            )));
        }
    }
    Ok(PointCloud2 {
        stamp_ns,
        frame_id,
        height,
        width,
        fields,
        is_bigendian,
        point_step,
        row_step,
        data: bytes,
    })
}

/// Bytes of a PointField datatype.
pub fn field_size(datatype: u8) -> Option<u32> {
    match datatype {
        1 | 2 => Some(1),
        3 | 4 => Some(2),
        5..=7 => Some(4),
        8 => Some(8),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cut_message_is_an_error_naming_where() {
        let mut m = vec![0, 1, 0, 0];
        m.extend_from_slice(&5i32.to_le_bytes());
        m.extend_from_slice(&7u32.to_le_bytes());
        m.extend_from_slice(&6u32.to_le_bytes());
        m.extend_from_slice(b"hesai\0\0\0");
        m.extend_from_slice(&500u32.to_le_bytes());
        let e = scan_packets(PacketMessage::Pandar, &m)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("PandarScan") && e.contains("500 elements"),
            "{e}"
        );
        let e = scan_packets(PacketMessage::Pandar, &m[..10])
            .unwrap_err()
            .to_string();
        assert!(e.contains("ends inside"), "{e}");
        assert!(Cdr::new(&[0, 9, 0, 0], "x").is_err());
    }
}
