//! Data packets in, whole frames out: the same firing-level cut as the file index (a frame
//! ends where the azimuth wraps past the cut), so a frame received live equals the frame
//! decoded from a recording of the same packets.

use crate::cloud::{FrameMeta, PointCloud};
use crate::velodyne::index::{WRAP_SLACK_CDEG, relative_azimuth_cdeg};
use crate::velodyne::packet::{BLOCKS, DataPacket};
use crate::velodyne::{DecodeOptions, FrameDecoder, ReturnMode, SensorModel};

/// Packets looked at before the model is decided (the packet period tells VLP-16 from
/// HDL-32E when the product byte does not).
const WARM_UP_PACKETS: usize = 8;

/// Cuts a live stream of data packets into frames at an azimuth, decoding as it goes.
pub struct FrameSplitter {
    options: DecodeOptions,
    /// Azimuth where frames are cut, 0.01°.
    cut_cdeg: f64,
    model: Option<(SensorModel, ReturnMode)>,
    warm_up: Vec<Vec<u8>>,
    decoder: Option<FrameDecoder>,
    prev_rel: Option<f64>,
    started: bool,
    frames: usize,
    frame_start_us: Option<u32>,
    last_firing_us: Option<u32>,
    /// Why the stream cannot be decoded (unknown return mode or sensor); set once.
    pub error: Option<String>,
}

impl FrameSplitter {
    /// A splitter cutting frames at `cut_cdeg` (0.01°).
    pub fn new(options: DecodeOptions, cut_cdeg: u16) -> Self {
        Self {
            options,
            cut_cdeg: f64::from(cut_cdeg),
            model: None,
            warm_up: Vec::new(),
            decoder: None,
            prev_rel: None,
            started: false,
            frames: 0,
            frame_start_us: None,
            last_firing_us: None,
            error: None,
        }
    }

    /// The model and return mode, once the warm-up packets told them.
    pub fn model(&self) -> Option<(SensorModel, ReturnMode)> {
        self.model
    }

    /// Takes one data packet's payload; returns the frames it completed.
    pub fn push(&mut self, payload: &[u8]) -> Vec<PointCloud> {
        if self.model.is_none() {
            self.warm_up.push(payload.to_vec());
            if self.warm_up.len() < WARM_UP_PACKETS {
                return Vec::new();
            }
            self.decide();
            let packets = std::mem::take(&mut self.warm_up);
            return packets.iter().flat_map(|p| self.split(p)).collect();
        }
        self.split(payload)
    }

    fn decide(&mut self) {
        let parsed: Vec<DataPacket<'_>> = self
            .warm_up
            .iter()
            .filter_map(|p| DataPacket::parse(p))
            .collect();
        let Some(first) = parsed.first() else { return };
        let Some(mode) = first.return_mode() else {
            self.error = Some(format!(
                "unknown return mode byte 0x{:02x}: not a Velodyne VLP-16, VLP-32C or HDL-32E data stream",
                first.return_mode_byte()
            ));
            return;
        };
        let mut deltas: Vec<f64> = parsed
            .windows(2)
            .map(|w| f64::from(w[1].timestamp_us().wrapping_sub(w[0].timestamp_us())))
            .filter(|d| *d > 0.0 && *d < 10_000.0)
            .collect();
        deltas.sort_by(f64::total_cmp);
        let period = deltas.get(deltas.len() / 2).copied();
        match SensorModel::detect(first.product_byte(), period, mode) {
            Some(m) => match FrameDecoder::new(m, mode, &self.options) {
                Ok(decoder) => {
                    self.decoder = Some(decoder);
                    self.model = Some((m, mode));
                }
                Err(e) => self.error = Some(e.to_string()),
            },
            None => {
                self.error = Some(format!(
                    "unknown sensor (product byte 0x{:02x}); tiepoint decodes VLP-16, VLP-32C and HDL-32E",
                    first.product_byte()
                ))
            }
        }
    }

    fn split(&mut self, payload: &[u8]) -> Vec<PointCloud> {
        let (Some((model, mode)), Some(decoder), Some(p)) = (
            self.model,
            self.decoder.as_mut(),
            DataPacket::parse(payload),
        ) else {
            return Vec::new();
        };
        let dual = mode == ReturnMode::Dual;
        let firings = if dual { BLOCKS / 2 } else { BLOCKS };
        let mut done = Vec::new();
        let mut from = 0;
        let ts = p.timestamp_us();
        for f in 0..firings {
            let i = if dual { 2 * f } else { f };
            let Some(rel) = relative_azimuth_cdeg(&p, i, self.cut_cdeg) else {
                continue;
            };
            let wrapped = self.prev_rel.is_some_and(|pr| rel + WRAP_SLACK_CDEG < pr);
            self.prev_rel = Some(rel);
            let firing_us = (f64::from(ts) + f as f64 * model.block_period_us()).round() as u32;
            if !self.started {
                self.started = true;
                self.frame_start_us = Some(firing_us);
            } else if wrapped {
                decoder.push(&p, from, f);
                from = f;
                let meta = FrameMeta {
                    index: self.frames,
                    sensor_model: Some(model),
                    sensor_name: None,
                    return_mode: Some(mode),
                    start_time_us: self.frame_start_us.map(i64::from),
                    end_time_us: self.last_firing_us.map(i64::from),
                    time_is_utc: false,
                };
                // `finish` starts the next frame afresh, as the file decoder starts each
                // frame: the same packets then give the same points, bit for bit.
                done.push(decoder.finish(meta));
                self.frames += 1;
                self.frame_start_us = Some(firing_us);
            }
            self.last_firing_us = Some(firing_us);
        }
        decoder.push(&p, from, firings);
        done
    }
}
