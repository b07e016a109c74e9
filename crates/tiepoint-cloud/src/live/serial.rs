//! A GNSS receiver's serial port (USB-serial adapters, a receiver's own USB CDC port) opened
//! for reading NMEA: raw 8-N-1 at the receiver's speed, with a read timeout so a quiet port
//! is not mistaken for its end and a closed rover stops its reader thread.
//!
//! Only the termios part needs the operating system; a path that is not a terminal (a log
//! file, a named pipe) is read as it is.

use std::fs::File;

/// Speeds GNSS receivers are set to, slowest first.
pub const BAUD_RATES: [u32; 9] = [
    4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600,
];

/// How long one read waits on a quiet port before the reader looks up (tenths of a second,
/// termios VTIME; the COM port's read timeout on Windows).
const READ_TIMEOUT_DS: u8 = 5;

/// An opened port: the file and whether it is a terminal (where a read of 0 bytes means
/// "nothing yet", not "end of file").
pub struct SerialPort {
    /// The opened device.
    pub file: File,
    /// Whether it is a terminal (else a plain file or pipe: 0 bytes means its end).
    pub is_terminal: bool,
}

/// Why a serial port could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SerialError {
    /// The device could not be opened.
    #[error(
        "cannot open the serial port {path}: {why} (is the receiver plugged in, and may this user read it? on Linux add yourself to the dialout group)"
    )]
    Open {
        /// The device path.
        path: String,
        /// The system's error.
        why: String,
    },
    /// The speed is not one this system sets.
    #[error(
        "{baud} baud is not a serial speed this system sets; use one of {}",
        list_rates()
    )]
    Speed {
        /// The speed asked for.
        baud: u32,
    },
    /// The terminal settings could not be applied.
    #[error("cannot set the serial port {path} to {what}: {why}")]
    Configure {
        /// The device path.
        path: String,
        /// The setting (speed, raw mode, …).
        what: String,
        /// The system's error.
        why: String,
    },
}

fn list_rates() -> String {
    BAUD_RATES
        .iter()
        .map(u32::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Whether a rover address names a serial port (`/dev/ttyUSB0`, `COM3`, `\\.\COM12`) rather
/// than a TCP `host:port`.
pub fn looks_like_port(addr: &str) -> bool {
    let a = addr.trim();
    let com = |s: &str| {
        s.len() > 3
            && s.get(..3).is_some_and(|c| c.eq_ignore_ascii_case("com"))
            && s.bytes().skip(3).all(|b| b.is_ascii_digit())
    };
    a.starts_with('/') || com(a) || a.strip_prefix("\\\\.\\").is_some_and(com)
}

/// Opens `path`; on a terminal sets raw 8-N-1, the read timeout and, when given, `baud`.
pub fn open(path: &str, baud: Option<u32>) -> Result<SerialPort, SerialError> {
    if let Some(b) = baud
        && !BAUD_RATES.contains(&b)
    {
        return Err(SerialError::Speed { baud: b });
    }
    let file = open_file(path).map_err(|e| SerialError::Open {
        path: path.to_string(),
        why: e.to_string(),
    })?;
    let is_terminal = configure(&file, path, baud)?;
    Ok(SerialPort { file, is_terminal })
}

#[cfg(unix)]
fn open_file(path: &str) -> std::io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    // O_NOCTTY: a receiver must never become this process's controlling terminal.
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOCTTY)
        .open(path)
}

/// `COM3` → `\\.\COM3`: Windows opens COM10 and above only by the device name, and the
/// device name works for every port.
#[cfg(windows)]
fn open_file(path: &str) -> std::io::Result<File> {
    let path = path.trim();
    let port = looks_like_port(path) && !path.starts_with('/');
    let device = if port && !path.starts_with('\\') {
        format!("\\\\.\\{path}")
    } else {
        path.to_string()
    };
    use std::os::windows::fs::OpenOptionsExt;
    // A COM port is opened for writing too, as its settings calls want, and not shared
    // (comm devices must be opened exclusively); a log file is read as any file.
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    if port {
        options.write(true).share_mode(0);
    }
    options.open(device)
}

#[cfg(not(any(unix, windows)))]
fn open_file(path: &str) -> std::io::Result<File> {
    File::open(path)
}

#[cfg(unix)]
fn configure(file: &File, path: &str, baud: Option<u32>) -> Result<bool, SerialError> {
    use std::os::fd::AsRawFd;
    let fd = file.as_raw_fd();
    // SAFETY: `fd` is open for the whole call; termios is plain data filled by tcgetattr.
    if unsafe { libc::isatty(fd) } != 1 {
        return Ok(false);
    }
    let failed = |what: &str| SerialError::Configure {
        path: path.to_string(),
        what: what.to_string(),
        why: std::io::Error::last_os_error().to_string(),
    };
    let mut t: libc::termios = unsafe { std::mem::zeroed() };
    if unsafe { libc::tcgetattr(fd, &mut t) } != 0 {
        return Err(failed("raw mode"));
    }
    unsafe { libc::cfmakeraw(&mut t) };
    t.c_cflag |= libc::CLOCAL | libc::CREAD;
    t.c_cc[libc::VMIN] = 0;
    t.c_cc[libc::VTIME] = READ_TIMEOUT_DS;
    if let Some(b) = baud {
        let speed = speed_constant(b).ok_or(SerialError::Speed { baud: b })?;
        let what = format!("{b} baud");
        if unsafe { libc::cfsetispeed(&mut t, speed) } != 0
            || unsafe { libc::cfsetospeed(&mut t, speed) } != 0
        {
            return Err(failed(&what));
        }
    }
    if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &t) } != 0 {
        return Err(failed(
            &baud.map_or("raw mode".into(), |b| format!("{b} baud")),
        ));
    }
    Ok(true)
}

/// A COM port: 8-N-1 at `baud` (else the speed Device Manager set), DTR and RTS on (some
/// receivers send only then), and reads that return what has come within the timeout.
#[cfg(windows)]
fn configure(file: &File, path: &str, baud: Option<u32>) -> Result<bool, SerialError> {
    use std::os::windows::io::AsRawHandle;
    let handle = file.as_raw_handle();
    let mut dcb = windows_comm::Dcb {
        dcb_length: std::mem::size_of::<windows_comm::Dcb>() as u32,
        ..Default::default()
    };
    // SAFETY: `handle` is open for the whole call; the DCB is sized as the call expects.
    if unsafe { windows_comm::GetCommState(handle, &mut dcb) } == 0 {
        // Not a COM port (a log file, a named pipe): read as it is.
        return Ok(false);
    }
    let failed = |what: &str| SerialError::Configure {
        path: path.to_string(),
        what: what.to_string(),
        why: std::io::Error::last_os_error().to_string(),
    };
    if let Some(b) = baud {
        dcb.baud_rate = b;
    }
    dcb.flags = windows_comm::F_BINARY | windows_comm::DTR_ENABLE | windows_comm::RTS_ENABLE;
    dcb.byte_size = 8;
    dcb.parity = 0; // NOPARITY
    dcb.stop_bits = 0; // ONESTOPBIT
    // SAFETY: as above.
    if unsafe { windows_comm::SetCommState(handle, &dcb) } == 0 {
        return Err(failed(
            &baud.map_or("8-N-1".into(), |b| format!("{b} baud")),
        ));
    }
    // MAXDWORD, MAXDWORD, T: a read returns at once with what is there, else waits up to T
    // for the first byte and returns 0 bytes (nothing yet, as VTIME does on a terminal).
    let timeouts = windows_comm::CommTimeouts {
        read_interval: u32::MAX,
        read_total_multiplier: u32::MAX,
        read_total_constant: u32::from(READ_TIMEOUT_DS) * 100,
        write_total_multiplier: 0,
        write_total_constant: 0,
    };
    // SAFETY: as above.
    if unsafe { windows_comm::SetCommTimeouts(handle, &timeouts) } == 0 {
        return Err(failed("a read timeout"));
    }
    Ok(true)
}

/// The kernel32 serial calls and structures (winbase.h).
#[cfg(windows)]
mod windows_comm {
    use std::ffi::c_void;

    pub const F_BINARY: u32 = 1;
    /// fDtrControl = DTR_CONTROL_ENABLE (bits 4–5).
    pub const DTR_ENABLE: u32 = 1 << 4;
    /// fRtsControl = RTS_CONTROL_ENABLE (bits 12–13).
    pub const RTS_ENABLE: u32 = 1 << 12;

    /// `DCB`: its bit fields are the one `flags` word.
    #[repr(C)]
    #[derive(Default)]
    pub struct Dcb {
        pub dcb_length: u32,
        pub baud_rate: u32,
        pub flags: u32,
        pub w_reserved: u16,
        pub xon_lim: u16,
        pub xoff_lim: u16,
        pub byte_size: u8,
        pub parity: u8,
        pub stop_bits: u8,
        pub xon_char: i8,
        pub xoff_char: i8,
        pub error_char: i8,
        pub eof_char: i8,
        pub evt_char: i8,
        pub w_reserved1: u16,
    }

    /// `COMMTIMEOUTS`, milliseconds.
    #[repr(C)]
    pub struct CommTimeouts {
        pub read_interval: u32,
        pub read_total_multiplier: u32,
        pub read_total_constant: u32,
        pub write_total_multiplier: u32,
        pub write_total_constant: u32,
    }

    #[link(name = "kernel32")]
    unsafe extern "system" {
        pub fn GetCommState(file: *mut c_void, dcb: *mut Dcb) -> i32;
        pub fn SetCommState(file: *mut c_void, dcb: *const Dcb) -> i32;
        pub fn SetCommTimeouts(file: *mut c_void, timeouts: *const CommTimeouts) -> i32;
    }

    // winbase.h's DCB is 28 bytes.
    const _: () = assert!(std::mem::size_of::<Dcb>() == 28);
}

#[cfg(not(any(unix, windows)))]
fn configure(_file: &File, _path: &str, _baud: Option<u32>) -> Result<bool, SerialError> {
    Ok(false)
}

#[cfg(unix)]
pub(crate) fn speed_constant(baud: u32) -> Option<libc::speed_t> {
    Some(match baud {
        4800 => libc::B4800,
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115200 => libc::B115200,
        230400 => libc::B230400,
        #[cfg(any(target_os = "linux", target_os = "android"))]
        460800 => libc::B460800,
        #[cfg(any(target_os = "linux", target_os = "android"))]
        921600 => libc::B921600,
        _ => return None,
    })
}

/// The input speed a terminal is set to, in baud (for tests and the status line).
#[cfg(unix)]
pub fn input_baud(file: &File) -> Option<u32> {
    use std::os::fd::AsRawFd;
    let mut t: libc::termios = unsafe { std::mem::zeroed() };
    if unsafe { libc::tcgetattr(file.as_raw_fd(), &mut t) } != 0 {
        return None;
    }
    let speed = unsafe { libc::cfgetispeed(&t) };
    BAUD_RATES
        .into_iter()
        .find(|&b| speed_constant(b) == Some(speed))
}

/// A pseudo-terminal pair: the writable master and the path of its slave, a real terminal
/// that behaves as a USB-serial adapter does. For tests and demos of serial input without a
/// receiver.
#[cfg(target_os = "linux")]
pub fn pseudo_terminal() -> std::io::Result<(File, String)> {
    use std::os::fd::FromRawFd;
    let err = std::io::Error::last_os_error;
    // SAFETY: plain libc calls on a descriptor this function owns until it returns it in a
    // File; `name` is NUL-terminated by ptsname_r.
    unsafe {
        let fd = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY);
        if fd < 0 {
            return Err(err());
        }
        let master = File::from_raw_fd(fd);
        let mut name = [0 as libc::c_char; 128];
        if libc::grantpt(fd) != 0
            || libc::unlockpt(fd) != 0
            || libc::ptsname_r(fd, name.as_mut_ptr(), name.len()) != 0
        {
            return Err(err());
        }
        let slave = std::ffi::CStr::from_ptr(name.as_ptr())
            .to_string_lossy()
            .into_owned();
        Ok((master, slave))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_and_tcp_addresses_are_told_apart() {
        for port in [
            "/dev/ttyUSB0",
            "COM3",
            "com12",
            "\\\\.\\COM12",
            " /dev/ttyACM0 ",
        ] {
            assert!(looks_like_port(port), "{port}");
        }
        for tcp in [
            "192.168.1.50:5017",
            "rover.local:2101",
            "COM",
            "COMPUTER:80",
            "[::1]:5017",
            "co€1",
        ] {
            assert!(!looks_like_port(tcp), "{tcp}");
        }
    }

    #[test]
    fn an_odd_speed_is_refused_with_the_list() {
        let e = open("/dev/null", Some(12345)).err().unwrap().to_string();
        assert!(e.contains("12345") && e.contains("115200"), "{e}");
    }

    #[test]
    fn a_plain_file_is_read_as_it_is() {
        let f = tempfile::NamedTempFile::new().unwrap();
        let p = open(f.path().to_str().unwrap(), Some(9600)).unwrap();
        assert!(!p.is_terminal);
    }

    #[test]
    fn a_missing_port_names_itself_and_the_fix() {
        let e = open("/dev/ttyNOPE9", None).err().unwrap().to_string();
        assert!(
            e.contains("/dev/ttyNOPE9") && e.contains("plugged in"),
            "{e}"
        );
    }
}
