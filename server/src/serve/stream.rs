//! A run's recording read from SQLite one chunk at a time, so that an hour at 20 kHz
//! (72 million samples) downloads and plots in bounded memory:
//!
//! - [`ChunkCursor`] reads the chunks of `run_chunks` in order, one query each;
//! - [`download`] streams the recording as CSV, JSON or MAT v5 (the same columns
//!   `t, r, u, y` as [`crate::serve::runs::run_recording`] and the same CSV and JSON
//!   text as the in-memory writers; MAT's double vectors are written uncompressed, since
//!   a compressed element's size must be known before its bytes), or sends it as HDF5
//!   built in a file first ([`crate::serve::run_h5`]);
//! - [`plot_subset`] reduces the run to the samples a plot can show: per fine time
//!   bucket the extremes of each signal, and for the hysteresis loop the path thinned
//!   at the finest pixel scale, a few megabytes whatever the length.

use std::path::Path;

use axum::body::{Body, Bytes};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use realtime::Sample;
use sqlx::SqlitePool;

use crate::serve::chunks;
use crate::serve::error::{ApiError, ApiResult};

/// Reads a run's chunks in order, one at a time.
#[derive(Debug, Clone)]
pub struct ChunkCursor {
    pool: SqlitePool,
    run_id: i64,
    next_seq: i64,
}

impl ChunkCursor {
    /// A cursor at the first chunk of run `run_id`.
    pub fn new(pool: SqlitePool, run_id: i64) -> Self {
        Self {
            pool,
            run_id,
            next_seq: 0,
        }
    }

    /// The next chunk's samples; `None` after the last.
    pub async fn next(&mut self) -> ApiResult<Option<Vec<Sample>>> {
        let row: Option<(i64, Vec<u8>)> = sqlx::query_as(
            "SELECT seq, data FROM run_chunks WHERE run_id = ? AND seq >= ? ORDER BY seq LIMIT 1",
        )
        .bind(self.run_id)
        .bind(self.next_seq)
        .fetch_optional(&self.pool)
        .await?;
        let Some((seq, data)) = row else {
            return Ok(None);
        };
        self.next_seq = seq + 1;
        let mut out = Vec::with_capacity(data.len() / chunks::RECORD_BYTES);
        chunks::decode(&data, &mut out).ok_or_else(|| {
            ApiError::internal("reading a recording", &"a chunk of partial records")
        })?;
        Ok(Some(out))
    }
}

/// What a streamed recording needs of its run.
#[derive(Debug, Clone)]
pub struct RunSource {
    /// The lab database.
    pub pool: SqlitePool,
    /// The run.
    pub run_id: i64,
    /// Its sample rate, Hz.
    pub sample_rate_hz: f64,
    /// The unit of `r` and `y`.
    pub unit: String,
}

impl RunSource {
    /// The first sample's tick (the time base starts there), if any sample is stored.
    async fn first_k(&self) -> ApiResult<Option<u64>> {
        let k0: Option<i64> =
            sqlx::query_scalar("SELECT k0 FROM run_chunks WHERE run_id = ? ORDER BY seq LIMIT 1")
                .bind(self.run_id)
                .fetch_optional(&self.pool)
                .await?;
        Ok(k0.map(|k| k as u64))
    }

    /// Samples stored, counted from the chunks (the run row's count may lag).
    pub(crate) async fn count(&self) -> ApiResult<u64> {
        let n: Option<i64> = sqlx::query_scalar("SELECT SUM(n) FROM run_chunks WHERE run_id = ?")
            .bind(self.run_id)
            .fetch_one(&self.pool)
            .await?;
        Ok(n.unwrap_or(0) as u64)
    }
}

/// The formats a recording downloads as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, utoipa::ToSchema)]
#[schema(as = RecordingFormat, rename_all = "lowercase")]
pub enum Format {
    /// `t,r,u,y` rows.
    Csv,
    /// `piezolab.recording/1`.
    Json,
    /// MATLAB level 5, one double N×1 vector per column.
    Mat,
    /// HDF5, float64 datasets with the run's metadata (docs/recording-h5.md).
    H5,
}

impl Format {
    /// The names [`Format::from_name`] knows, for messages.
    pub const NAMES: &str = "csv, json, mat, h5";

    /// The format called `name` (`csv`, `json`, `mat`, `h5`), if any.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "csv" => Some(Self::Csv),
            "json" => Some(Self::Json),
            "mat" => Some(Self::Mat),
            "h5" => Some(Self::H5),
            _ => None,
        }
    }

    /// The format of `?format=` (default CSV), or 400 naming the allowed ones.
    pub fn of(text: Option<&str>) -> ApiResult<Self> {
        let text = text.unwrap_or("csv");
        Self::from_name(text).ok_or_else(|| {
            ApiError::field(
                StatusCode::BAD_REQUEST,
                "format",
                format!("query `format`: `{text}` is not allowed"),
                Self::NAMES,
            )
        })
    }

    /// The format's name, as [`Format::from_name`] takes it (and the file extension).
    pub fn name(self) -> &'static str {
        self.mime_and_ext().1
    }

    fn mime_and_ext(self) -> (&'static str, &'static str) {
        match self {
            Self::Csv => ("text/csv", "csv"),
            Self::Json => ("application/json", "json"),
            Self::Mat => ("application/x-matlab-data", "mat"),
            Self::H5 => ("application/x-hdf5", "h5"),
        }
    }
}

/// One column of the streamed recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Col {
    T,
    R,
    U,
    Y,
}

const COLUMNS: [Col; 4] = [Col::T, Col::R, Col::U, Col::Y];

impl Col {
    fn name(self) -> &'static str {
        match self {
            Col::T => "t",
            Col::R => "r",
            Col::U => "u",
            Col::Y => "y",
        }
    }
}

/// How sample `i` (counted from the first stored one) reads in each column.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TimeBase {
    /// Time of the first stored sample, s.
    pub(crate) t0_s: f64,
    /// Samples per second.
    pub(crate) fs_hz: f64,
}

impl TimeBase {
    /// The time base of `src`'s stored samples, and how many there are.
    pub(crate) async fn of(src: &RunSource) -> ApiResult<(Self, u64)> {
        let k0 = src.first_k().await?.unwrap_or(0);
        let n = src.count().await?;
        let base = Self {
            t0_s: k0 as f64 / src.sample_rate_hz,
            fs_hz: src.sample_rate_hz,
        };
        Ok((base, n))
    }

    /// The time of sample `i`, s: the `t` of every format.
    pub(crate) fn time_s(self, i: u64) -> f64 {
        // As `Recording::time_at_s`.
        self.t0_s + i as f64 / self.fs_hz
    }

    fn value(self, col: Col, i: u64, s: &Sample) -> f64 {
        match col {
            Col::T => self.time_s(i),
            Col::R => s.r,
            Col::U => s.u_v,
            Col::Y => s.y,
        }
    }
}

/// The recording of `src` as a file download named `stem.ext`; an HDF5 file is built in
/// `data_dir` first.
pub async fn download(
    src: RunSource,
    format: Format,
    stem: &str,
    data_dir: &Path,
) -> ApiResult<Response> {
    let (base, n) = TimeBase::of(&src).await?;
    let (body, len) = match format {
        Format::Csv => (Body::from_stream(csv(src, base)), None),
        Format::Json => (Body::from_stream(json(src, base)), None),
        Format::Mat => (Body::from_stream(mat(src, base, n)), None),
        Format::H5 => {
            let (body, len) = crate::serve::run_h5::body(src, data_dir).await?;
            (body, Some(len))
        }
    };
    let (mime, ext) = format.mime_and_ext();
    let mut response = (
        [
            (header::CONTENT_TYPE, mime.to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{stem}.{ext}\""),
            ),
        ],
        body,
    )
        .into_response();
    if let Some(len) = len {
        response
            .headers_mut()
            .insert(header::CONTENT_LENGTH, header::HeaderValue::from(len));
    }
    Ok(response)
}

type Piece = Result<Bytes, std::io::Error>;

fn io_error(e: ApiError) -> std::io::Error {
    std::io::Error::other(e.body.error)
}

/// Passes over the chunks, once per entry of `passes`: `head` bytes first, then each
/// chunk's bytes as `body` formats them, then `tail`.
struct Pass {
    head: Vec<u8>,
    col: Col,
    tail: Vec<u8>,
}

/// The chunks of `src` formatted by `each` (chunk, index of its first sample, column),
/// pass after pass.
fn passes(
    src: RunSource,
    passes: Vec<Pass>,
    each: fn(&[Sample], u64, Col, TimeBase, &mut Vec<u8>, &mut bool),
    base: TimeBase,
) -> impl futures_util::Stream<Item = Piece> + Send + 'static {
    struct State {
        cursor: ChunkCursor,
        src: RunSource,
        passes: std::vec::IntoIter<Pass>,
        current: Option<Pass>,
        started: bool,
        i: u64,
        first: bool,
    }
    let mut passes = passes.into_iter();
    let current = passes.next();
    let state = State {
        cursor: ChunkCursor::new(src.pool.clone(), src.run_id),
        src,
        passes,
        current,
        started: false,
        i: 0,
        first: true,
    };
    futures_util::stream::unfold(state, move |mut st| async move {
        let pass = st.current.as_mut()?;
        if !st.started {
            st.started = true;
            let head = std::mem::take(&mut pass.head);
            return Some((Ok(Bytes::from(head)), st));
        }
        match st.cursor.next().await {
            Err(e) => {
                st.current = None;
                Some((Err(io_error(e)), st))
            }
            Ok(Some(chunk)) => {
                let mut out = Vec::with_capacity(chunk.len() * 26);
                each(&chunk, st.i, pass.col, base, &mut out, &mut st.first);
                st.i += chunk.len() as u64;
                Some((Ok(Bytes::from(out)), st))
            }
            Ok(None) => {
                let tail = std::mem::take(&mut pass.tail);
                st.current = st.passes.next();
                st.cursor = ChunkCursor::new(st.src.pool.clone(), st.src.run_id);
                (st.started, st.i, st.first) = (false, 0, true);
                Some((Ok(Bytes::from(tail)), st))
            }
        }
    })
}

fn csv(src: RunSource, base: TimeBase) -> impl futures_util::Stream<Item = Piece> + Send {
    let pass = Pass {
        head: b"t,r,u,y\n".to_vec(),
        col: Col::T,
        tail: Vec::new(),
    };
    passes(src, vec![pass], csv_rows, base)
}

/// A chunk's rows `t,r,u,y`, each value the shortest decimal that reads back the same.
fn csv_rows(chunk: &[Sample], i0: u64, _: Col, base: TimeBase, out: &mut Vec<u8>, _: &mut bool) {
    let mut float = zmij::Buffer::new();
    for (j, s) in chunk.iter().enumerate() {
        for (c, col) in COLUMNS.into_iter().enumerate() {
            if c > 0 {
                out.push(b',');
            }
            out.extend_from_slice(float.format(base.value(col, i0 + j as u64, s)).as_bytes());
        }
        out.push(b'\n');
    }
}

fn json(src: RunSource, base: TimeBase) -> impl futures_util::Stream<Item = Piece> + Send {
    let unit = serde_json::to_string(&src.unit).unwrap_or_else(|_| "\"\"".to_owned());
    let mut float = zmij::Buffer::new();
    let fs = float.format(base.fs_hz).to_owned();
    let t0 = float.format(base.t0_s).to_owned();
    let head = format!(
        "{{\"format\":{},\"sample_rate_hz\":{fs},\"t0_s\":{t0},\"columns\":[",
        serde_json::to_string(crate::recording::json::FORMAT).unwrap_or_default(),
    );
    let columns = [
        (Col::R, unit.as_str()),
        (Col::U, "\"V\""),
        (Col::Y, unit.as_str()),
    ];
    let list = columns
        .iter()
        .enumerate()
        .map(|(c, (col, unit))| Pass {
            head: format!(
                "{}{{\"name\":\"{}\",\"unit\":{unit},\"values\":[",
                if c == 0 { head.as_str() } else { "" },
                col.name()
            )
            .into_bytes(),
            col: *col,
            tail: if c + 1 < columns.len() { "]}," } else { "]}]}" }
                .as_bytes()
                .to_vec(),
        })
        .collect();
    passes(src, list, json_values, base)
}

/// A chunk's values of one column, comma-separated.
fn json_values(
    chunk: &[Sample],
    i0: u64,
    col: Col,
    base: TimeBase,
    out: &mut Vec<u8>,
    first: &mut bool,
) {
    let mut float = zmij::Buffer::new();
    for (j, s) in chunk.iter().enumerate() {
        if !*first {
            out.push(b',');
        }
        *first = false;
        out.extend_from_slice(float.format(base.value(col, i0 + j as u64, s)).as_bytes());
    }
}

fn mat(src: RunSource, base: TimeBase, n: u64) -> impl futures_util::Stream<Item = Piece> + Send {
    let list = COLUMNS
        .into_iter()
        .enumerate()
        .map(|(c, col)| {
            let mut head = if c == 0 { mat_header() } else { Vec::new() };
            head.extend_from_slice(&mat_vector_head(col.name(), n));
            Pass {
                head,
                col,
                tail: Vec::new(),
            }
        })
        .collect();
    passes(src, list, mat_values, base)
}

/// The 128-byte MAT level-5 file header: text, subsystem offset, version 0x0100, `IM`.
fn mat_header() -> Vec<u8> {
    let mut h = vec![b' '; 116];
    let text = b"MATLAB 5.0 MAT-file, Platform: piezolab";
    h[..text.len()].copy_from_slice(text);
    h.extend_from_slice(&[0; 8]);
    h.extend_from_slice(&0x0100u16.to_le_bytes());
    h.extend_from_slice(b"IM");
    h
}

/// A miMATRIX element's tag and sub-elements up to the data of a double N×1 vector
/// named `name` (at most 63 ASCII characters, as MATLAB names are).
fn mat_vector_head(name: &str, n: u64) -> Vec<u8> {
    const MI_INT8: u32 = 1;
    const MI_INT32: u32 = 5;
    const MI_UINT32: u32 = 6;
    const MI_DOUBLE: u32 = 9;
    const MI_MATRIX: u32 = 14;
    const MX_DOUBLE_CLASS: u32 = 6;
    let name_padded = name.len().div_ceil(8) * 8;
    let data = n * 8;
    // Flags (16), dimensions (16), name (8 + padded), data (8 + n·8, a multiple of 8).
    let size = 16 + 16 + 8 + name_padded as u64 + 8 + data;
    let mut out = Vec::with_capacity(64 + name_padded);
    let u32le = |out: &mut Vec<u8>, v: u32| out.extend_from_slice(&v.to_le_bytes());
    u32le(&mut out, MI_MATRIX);
    u32le(&mut out, u32::try_from(size).unwrap_or(u32::MAX));
    u32le(&mut out, MI_UINT32);
    u32le(&mut out, 8);
    u32le(&mut out, MX_DOUBLE_CLASS);
    u32le(&mut out, 0);
    u32le(&mut out, MI_INT32);
    u32le(&mut out, 8);
    u32le(&mut out, u32::try_from(n).unwrap_or(u32::MAX));
    u32le(&mut out, 1);
    u32le(&mut out, MI_INT8);
    u32le(&mut out, name.len() as u32);
    out.extend_from_slice(name.as_bytes());
    out.resize(out.len() + name_padded - name.len(), 0);
    u32le(&mut out, MI_DOUBLE);
    u32le(&mut out, u32::try_from(data).unwrap_or(u32::MAX));
    out
}

/// A chunk's values of one column as little-endian doubles.
fn mat_values(
    chunk: &[Sample],
    i0: u64,
    col: Col,
    base: TimeBase,
    out: &mut Vec<u8>,
    _: &mut bool,
) {
    for (j, s) in chunk.iter().enumerate() {
        out.extend_from_slice(&base.value(col, i0 + j as u64, s).to_le_bytes());
    }
}

/// Fine time buckets of a plot's reduction: twice the widest plot, so that every
/// pixel column spans at least two of them.
pub const PLOT_BUCKETS: u64 = 2 * crate::run_plot::MAX_SIZE_PX as u64;

/// The samples of a run a plot shows, with their ticks.
#[derive(Debug, Clone, Default)]
pub struct PlotSubset {
    /// Tick k of each kept sample, increasing.
    pub k: Vec<u64>,
    /// r, u, y of each kept sample.
    pub r: Vec<f64>,
    /// Command, V.
    pub u_v: Vec<f64>,
    /// Reading.
    pub y: Vec<f64>,
    /// Samples in the run.
    pub total: u64,
    /// Tick of the first sample.
    pub k0: u64,
}

/// Reduces run `src` for a plot: per fine time bucket the first smallest and largest
/// r, y and r − y (what a min/max-per-column plot draws), and with `with_loop` the
/// (u, y) path, dropping moves below a pixel at the widest plot and halving its points
/// past a budget. Two passes over the chunks: the ranges, then the reduction.
pub async fn plot_subset(src: &RunSource, with_loop: bool) -> ApiResult<PlotSubset> {
    let total = src.count().await?;
    let k0 = src.first_k().await?.unwrap_or(0);
    let mut ranges = Ranges::default();
    if with_loop {
        let mut cursor = ChunkCursor::new(src.pool.clone(), src.run_id);
        while let Some(chunk) = cursor.next().await? {
            chunk.iter().for_each(|s| ranges.add(s));
        }
    }
    let mut buckets = Buckets::new(total);
    let mut thinner = with_loop.then(|| Thinner::new(&ranges));
    let mut cursor = ChunkCursor::new(src.pool.clone(), src.run_id);
    let mut i = 0u64;
    while let Some(chunk) = cursor.next().await? {
        for s in &chunk {
            buckets.add(i, s);
            if let Some(t) = thinner.as_mut() {
                t.add(i, s);
            }
            i += 1;
        }
    }
    let mut kept: Vec<(u64, Sample)> = buckets.into_kept();
    if let Some(t) = thinner {
        kept.extend(t.into_kept());
    }
    kept.sort_by_key(|(i, _)| *i);
    kept.dedup_by_key(|(i, _)| *i);
    let mut out = PlotSubset {
        total,
        k0,
        ..PlotSubset::default()
    };
    for (i, s) in kept {
        out.k.push(i);
        out.r.push(s.r);
        out.u_v.push(s.u_v);
        out.y.push(s.y);
    }
    Ok(out)
}

/// Smallest and largest finite u and y.
#[derive(Debug, Clone, Copy)]
struct Ranges {
    u: (f64, f64),
    y: (f64, f64),
}

impl Default for Ranges {
    fn default() -> Self {
        Self {
            u: (f64::INFINITY, f64::NEG_INFINITY),
            y: (f64::INFINITY, f64::NEG_INFINITY),
        }
    }
}

impl Ranges {
    fn add(&mut self, s: &Sample) {
        if s.u_v.is_finite() && s.y.is_finite() {
            self.u = (self.u.0.min(s.u_v), self.u.1.max(s.u_v));
            self.y = (self.y.0.min(s.y), self.y.1.max(s.y));
        }
    }
}

/// Per fine bucket, the index and sample of the first min and max of r, y and e.
struct Buckets {
    total: u64,
    slots: Vec<[Option<(u64, Sample, f64)>; 6]>,
}

impl Buckets {
    fn new(total: u64) -> Self {
        let n = PLOT_BUCKETS.min(total.max(1)) as usize;
        Self {
            total: total.max(1),
            slots: vec![[None; 6]; n],
        }
    }

    fn add(&mut self, i: u64, s: &Sample) {
        let b = ((i as u128 * self.slots.len() as u128) / self.total as u128) as usize;
        let Some(slot) = self.slots.get_mut(b) else {
            return;
        };
        for (m, v) in [s.r, s.y, s.r - s.y].into_iter().enumerate() {
            if !v.is_finite() {
                continue;
            }
            let (lo, hi) = (2 * m, 2 * m + 1);
            if slot[lo].is_none_or(|(_, _, x)| v < x) {
                slot[lo] = Some((i, *s, v));
            }
            if slot[hi].is_none_or(|(_, _, x)| v > x) {
                slot[hi] = Some((i, *s, v));
            }
        }
    }

    fn into_kept(self) -> Vec<(u64, Sample)> {
        self.slots
            .into_iter()
            .flat_map(|slot| slot.into_iter().flatten().map(|(i, s, _)| (i, s)))
            .collect()
    }
}

/// The (u, y) path thinned as it streams: a point is a candidate when it moved at
/// least a pixel (at the widest plot) from the last candidate; every `stride`-th
/// candidate is kept, and past the budget every other kept point is dropped and the
/// stride doubles.
struct Thinner {
    px_u: f64,
    px_y: f64,
    anchor: Option<(f64, f64)>,
    stride: u64,
    candidates: u64,
    kept: Vec<(u64, Sample)>,
    last: Option<(u64, Sample)>,
}

/// Points the streamed loop keeps at most (the plot thins them further to its own
/// budget at its own scale).
const LOOP_BUDGET: usize = 4 * crate::run_plot::MAX_LOOP_POINTS;

impl Thinner {
    fn new(r: &Ranges) -> Self {
        let px = f64::from(crate::run_plot::MAX_SIZE_PX);
        let scale = |(lo, hi): (f64, f64)| {
            let span = hi - lo;
            if span.is_finite() && span > 0.0 {
                px / span
            } else {
                1.0
            }
        };
        Self {
            px_u: scale(r.u),
            px_y: scale(r.y),
            anchor: None,
            stride: 1,
            candidates: 0,
            kept: Vec::new(),
            last: None,
        }
    }

    fn add(&mut self, i: u64, s: &Sample) {
        if !(s.u_v.is_finite() && s.y.is_finite()) {
            return;
        }
        self.last = Some((i, *s));
        let moved = self.anchor.is_none_or(|(u, y)| {
            ((s.u_v - u) * self.px_u).abs() >= 1.0 || ((s.y - y) * self.px_y).abs() >= 1.0
        });
        if !moved {
            return;
        }
        self.anchor = Some((s.u_v, s.y));
        if self.candidates.is_multiple_of(self.stride) {
            self.kept.push((i, *s));
            if self.kept.len() > LOOP_BUDGET {
                let mut n = 0;
                self.kept.retain(|_| {
                    n += 1;
                    n % 2 == 1
                });
                self.stride *= 2;
            }
        }
        self.candidates += 1;
    }

    fn into_kept(mut self) -> Vec<(u64, Sample)> {
        if let Some(last) = self.last {
            self.kept.push(last);
        }
        self.kept
    }
}
