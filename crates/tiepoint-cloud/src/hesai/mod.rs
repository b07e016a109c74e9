//! Hesai Pandar 40P, 64, XT32, XT16, QT64 and QT128: packet layouts, angle-correction
//! tables (built in per model, or a unit's own CSV), a frame index over a capture and frame
//! decoding, as nebula (tier4's Hesai driver) decodes them.

mod calibration;
mod capture;
mod frames;
mod model;

pub use calibration::{CalibrationError, HesaiCalibration};
pub use capture::{
    HesaiAngles, HesaiFrameEntry, HesaiIndex, HesaiSplitter, build_hesai_index, decode_hesai_frame,
    sniff_hesai,
};
pub use frames::HesaiCapture;
pub use model::{HesaiModel, HesaiPacket, Layout};
