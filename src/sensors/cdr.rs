//! A reader of ROS 2 CDR (XCDR1, little- or big-endian) for the messages the RealSense ROS 2
//! driver publishes: `sensor_msgs/msg/Image` and `sensor_msgs/msg/CameraInfo`.

/// What can go wrong decoding CDR.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("CDR: {0}")]
pub struct CdrError(pub String);

struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    big: bool,
}

impl<'a> Cursor<'a> {
    fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        if buf.len() < 4 {
            return Err(CdrError("message shorter than the CDR header".into()));
        }
        let big = match buf[1] {
            0x00 | 0x02 => true,
            0x01 | 0x03 => false,
            k => return Err(CdrError(format!("unknown CDR representation {k:#x}"))),
        };
        Ok(Self {
            buf: &buf[4..],
            pos: 0,
            big,
        })
    }

    fn align(&mut self, n: usize) {
        self.pos = self.pos.div_ceil(n) * n;
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|e| *e <= self.buf.len())
            .ok_or_else(|| {
                CdrError(format!(
                    "message ends at byte {} of {}",
                    self.buf.len(),
                    self.pos + n
                ))
            })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1)?[0])
    }

    fn u32(&mut self) -> Result<u32, CdrError> {
        self.align(4);
        let b: [u8; 4] = self
            .take(4)?
            .try_into()
            .map_err(|_| CdrError("short read".into()))?;
        Ok(if self.big {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(self.u32()? as i32)
    }

    fn f64(&mut self) -> Result<f64, CdrError> {
        self.align(8);
        let b: [u8; 8] = self
            .take(8)?
            .try_into()
            .map_err(|_| CdrError("short read".into()))?;
        Ok(if self.big {
            f64::from_be_bytes(b)
        } else {
            f64::from_le_bytes(b)
        })
    }

    fn string(&mut self) -> Result<String, CdrError> {
        let n = self.u32()? as usize;
        let b = self.take(n)?;
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(b.to_vec()).map_err(|_| CdrError("a string is not UTF-8".into()))
    }

    fn bytes(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.u32()? as usize;
        self.take(n)
    }

    fn f64s(&mut self, n: usize) -> Result<Vec<f64>, CdrError> {
        (0..n).map(|_| self.f64()).collect()
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// Stamp, nanoseconds.
    pub stamp_ns: u64,
    /// The frame.
    pub frame_id: String,
}

fn header(c: &mut Cursor<'_>) -> Result<Header, CdrError> {
    let sec = c.i32()?;
    let nsec = c.u32()?;
    let frame_id = c.string()?;
    Ok(Header {
        stamp_ns: (i64::from(sec).max(0) as u64) * 1_000_000_000 + u64::from(nsec),
        frame_id,
    })
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `rgb8`, `bgr8`, `16UC1`, `mono16`, ...
    pub encoding: String,
    /// Big-endian pixel data.
    pub is_bigendian: bool,
    /// Bytes per row.
    pub step: u32,
    /// The pixels.
    pub data: Vec<u8>,
}

/// Decodes a `sensor_msgs/msg/Image`.
pub fn image(buf: &[u8]) -> Result<Image, CdrError> {
    let mut c = Cursor::new(buf)?;
    let header = header(&mut c)?;
    let height = c.u32()?;
    let width = c.u32()?;
    let encoding = c.string()?;
    let is_bigendian = c.u8()? != 0;
    let step = c.u32()?;
    let data = c.bytes()?.to_vec();
    if (data.len() as u64) < u64::from(step) * u64::from(height) {
        return Err(CdrError(format!(
            "image data has {} bytes for {height} rows of {step}",
            data.len()
        )));
    }
    Ok(Image {
        header,
        height,
        width,
        encoding,
        is_bigendian,
        step,
        data,
    })
}

/// `sensor_msgs/msg/CameraInfo` (the parts used).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, ...
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Camera matrix, row-major.
    pub k: [f64; 9],
    /// Projection matrix, row-major.
    pub p: [f64; 12],
}

/// Decodes a `sensor_msgs/msg/CameraInfo`.
pub fn camera_info(buf: &[u8]) -> Result<CameraInfo, CdrError> {
    let mut c = Cursor::new(buf)?;
    let header = header(&mut c)?;
    let height = c.u32()?;
    let width = c.u32()?;
    let distortion_model = c.string()?;
    let n = c.u32()? as usize;
    if n > 64 {
        return Err(CdrError(format!("{n} distortion coefficients")));
    }
    let d = c.f64s(n)?;
    let k: [f64; 9] = c.f64s(9)?.try_into().map_err(|_| CdrError("K".into()))?;
    let _r = c.f64s(9)?;
    let p: [f64; 12] = c.f64s(12)?.try_into().map_err(|_| CdrError("P".into()))?;
    Ok(CameraInfo {
        header,
        height,
        width,
        distortion_model,
        d,
        k,
        p,
    })
}
