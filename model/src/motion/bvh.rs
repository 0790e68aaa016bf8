//! A robust BVH (Biovision hierarchy) reader and writer.
//!
//! Accepted: any order of the six channels per joint (any subset, no duplicates), End Sites,
//! CRLF or LF line ends, tabs, scientific notation, `Frames:`/`Frame Time:` with or without
//! spaces around the colon. Rejected with a typed error, never a panic: a declared frame
//! count that does not match the values present, non-finite numbers, and sizes past
//! [`BvhLimits`] (checked before anything is allocated for them).
//!
//! Semantics follow Blender's importer: a joint's position in its parent's frame is its
//! OFFSET, except along the axes it has position channels for, where the channel value
//! replaces the offset. A joint's rotation is the product of its rotation channels in the
//! order listed (`Zrotation Xrotation Yrotation` means `Rz * Rx * Ry`), angles in degrees.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3};

/// One channel of a BVH joint.
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    /// Parses a channel name, case-insensitively.
    pub fn parse(name: &str) -> Option<Channel> {
        Some(match name.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    /// The name as written in BVH files.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// Whether this is a rotation channel.
    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }
}

/// A joint of a BVH hierarchy.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhJoint {
    /// Name as written after ROOT/JOINT (inner whitespace collapsed to one space).
    pub name: String,
    /// Index of the parent joint (`None` for the root). Parents precede children.
    pub parent: Option<usize>,
    /// Rest offset from the parent, file units.
    pub offset: DVec3,
    /// Channels in file order.
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel within a frame's values.
    pub channel_start: usize,
    /// End Site offset, when the joint has one.
    pub end_site: Option<DVec3>,
}

/// Size limits that keep hostile or broken files from exhausting memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BvhLimits {
    /// Largest file read from disk, bytes.
    pub max_file_bytes: u64,
    /// Most joints in the hierarchy.
    pub max_joints: usize,
    /// Most frames.
    pub max_frames: usize,
    /// Most values in the MOTION block (frames x channels).
    pub max_values: usize,
}

impl Default for BvhLimits {
    fn default() -> Self {
        BvhLimits {
            max_file_bytes: 512 << 20,
            max_joints: 4096,
            max_frames: 10_000_000,
            max_values: 64_000_000,
        }
    }
}

/// Why a BVH file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    /// The file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not UTF-8 text.
    #[error("not a text file: invalid UTF-8 at byte {0}")]
    NotText(usize),
    /// Something past a size limit.
    #[error("{what} is {value}, more than the limit of {limit}")]
    TooLarge {
        /// What was too large.
        what: &'static str,
        /// Its size.
        value: u64,
        /// The limit.
        limit: u64,
    },
    /// A structural error at a line.
    #[error("line {line}: {message}")]
    Syntax {
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// The file ended early.
    #[error("unexpected end of file: expected {0}")]
    UnexpectedEnd(&'static str),
    /// A token that should have been a number.
    #[error("line {line}: expected a number, found `{token}`")]
    BadNumber {
        /// 1-based line number.
        line: usize,
        /// The offending token (truncated).
        token: String,
    },
    /// A NaN or infinite value.
    #[error("line {line}: non-finite number `{token}`")]
    NonFinite {
        /// 1-based line number.
        line: usize,
        /// The offending token.
        token: String,
    },
    /// The MOTION block's size disagrees with the header.
    #[error(
        "frame count mismatch: header declares {declared} frames x {channels} channels = \
         {expected} values, but the MOTION block has {found}{more}",
        more = if *.found > *.expected { " or more" } else { "" }
    )]
    FrameCountMismatch {
        /// Frames declared by `Frames:`.
        declared: usize,
        /// Channels per frame from the hierarchy.
        channels: usize,
        /// Values the header implies.
        expected: usize,
        /// Values present (reading stops one past `expected`).
        found: usize,
    },
    /// A header value that makes no sense.
    #[error("invalid {what}: {value}")]
    Invalid {
        /// Which value.
        what: &'static str,
        /// Its text.
        value: String,
    },
}

/// A parsed BVH file: hierarchy plus motion values.
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    /// Joints in file order (parents first).
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame as declared by `Frame Time:`.
    pub frame_time: f64,
    /// Number of frames.
    pub frame_count: usize,
    /// Channels per frame (sum over joints).
    pub channel_count: usize,
    /// Values, `frame_count * channel_count`, frame-major; rotations in degrees.
    pub values: Vec<f64>,
}

/// Whitespace tokenizer that keeps line numbers and splits braces off glued tokens.
struct Tokens<'a> {
    text: &'a str,
    pos: usize,
    line: usize,
    peeked: Option<(&'a str, usize)>,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str) -> Self {
        Tokens {
            text,
            pos: 0,
            line: 1,
            peeked: None,
        }
    }

    fn next(&mut self) -> Option<(&'a str, usize)> {
        if let Some(p) = self.peeked.take() {
            return Some(p);
        }
        let bytes = self.text.as_bytes();
        while self.pos < bytes.len() && bytes[self.pos].is_ascii_whitespace() {
            if bytes[self.pos] == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        if self.pos >= bytes.len() {
            return None;
        }
        let start = self.pos;
        if bytes[start] == b'{' || bytes[start] == b'}' {
            self.pos += 1;
            return Some((&self.text[start..start + 1], self.line));
        }
        while self.pos < bytes.len()
            && !bytes[self.pos].is_ascii_whitespace()
            && bytes[self.pos] != b'{'
            && bytes[self.pos] != b'}'
        {
            self.pos += 1;
        }
        Some((&self.text[start..self.pos], self.line))
    }

    fn peek(&mut self) -> Option<(&'a str, usize)> {
        if self.peeked.is_none() {
            self.peeked = self.next();
        }
        self.peeked
    }

    fn expect(&mut self, what: &'static str) -> Result<(&'a str, usize), BvhError> {
        self.next().ok_or(BvhError::UnexpectedEnd(what))
    }

    fn number(&mut self, what: &'static str) -> Result<f64, BvhError> {
        let (tok, line) = self.expect(what)?;
        parse_number(tok, line)
    }

    /// The rest of the current line joined by single spaces, stopping before a `{`.
    fn rest_of_line(&mut self, line: usize) -> String {
        let mut parts = Vec::new();
        while let Some((tok, l)) = self.peek() {
            if l != line || tok == "{" || tok == "}" {
                break;
            }
            parts.push(tok);
            self.next();
        }
        parts.join(" ")
    }
}

fn truncate(tok: &str) -> String {
    tok.chars().take(40).collect()
}

fn parse_number(tok: &str, line: usize) -> Result<f64, BvhError> {
    let v: f64 = tok.parse().map_err(|_| BvhError::BadNumber {
        line,
        token: truncate(tok),
    })?;
    if !v.is_finite() {
        return Err(BvhError::NonFinite {
            line,
            token: truncate(tok),
        });
    }
    Ok(v)
}

fn syntax(line: usize, message: impl Into<String>) -> BvhError {
    BvhError::Syntax {
        line,
        message: message.into(),
    }
}

impl Bvh {
    /// Reads and parses a BVH file with the default limits.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Bvh, BvhError> {
        Bvh::from_file_with_limits(path, &BvhLimits::default())
    }

    /// Reads and parses a BVH file; the file size is checked before reading.
    pub fn from_file_with_limits(
        path: impl AsRef<Path>,
        limits: &BvhLimits,
    ) -> Result<Bvh, BvhError> {
        let path = path.as_ref();
        let io = |source| BvhError::Io {
            path: path.to_path_buf(),
            source,
        };
        let len = std::fs::metadata(path).map_err(io)?.len();
        if len > limits.max_file_bytes {
            return Err(BvhError::TooLarge {
                what: "file size in bytes",
                value: len,
                limit: limits.max_file_bytes,
            });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        Bvh::parse_bytes(&bytes, limits)
    }

    /// Parses BVH bytes (must be UTF-8; a leading byte-order mark is skipped).
    pub fn parse_bytes(bytes: &[u8], limits: &BvhLimits) -> Result<Bvh, BvhError> {
        if bytes.len() as u64 > limits.max_file_bytes {
            return Err(BvhError::TooLarge {
                what: "file size in bytes",
                value: bytes.len() as u64,
                limit: limits.max_file_bytes,
            });
        }
        let text = std::str::from_utf8(bytes).map_err(|e| BvhError::NotText(e.valid_up_to()))?;
        Bvh::parse_with_limits(text, limits)
    }

    /// Parses BVH text with the default limits.
    pub fn parse(text: &str) -> Result<Bvh, BvhError> {
        Bvh::parse_with_limits(text, &BvhLimits::default())
    }

    /// Parses BVH text.
    pub fn parse_with_limits(text: &str, limits: &BvhLimits) -> Result<Bvh, BvhError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut t = Tokens::new(text);
        let (tok, line) = t.expect("HIERARCHY")?;
        if !tok.eq_ignore_ascii_case("HIERARCHY") {
            return Err(syntax(
                line,
                format!("expected HIERARCHY, found `{}`", truncate(tok)),
            ));
        }
        let (joints, channel_count) = parse_hierarchy(&mut t, limits)?;
        let (tok, line) = t.expect("MOTION")?;
        if tok.eq_ignore_ascii_case("ROOT") {
            return Err(syntax(line, "more than one ROOT is not supported"));
        }
        if !tok.eq_ignore_ascii_case("MOTION") {
            return Err(syntax(
                line,
                format!(
                    "expected MOTION after the hierarchy, found `{}`",
                    truncate(tok)
                ),
            ));
        }
        let frames = labelled_number(&mut t, "frames", "Frames:")?;
        if frames.fract() != 0.0 || frames < 0.0 {
            return Err(BvhError::Invalid {
                what: "frame count",
                value: frames.to_string(),
            });
        }
        if frames > limits.max_frames as f64 {
            return Err(BvhError::TooLarge {
                what: "declared frame count",
                value: frames as u64,
                limit: limits.max_frames as u64,
            });
        }
        let frame_count = frames as usize;
        if frame_count == 0 {
            return Err(BvhError::Invalid {
                what: "frame count",
                value: "0 (the file has no motion)".into(),
            });
        }
        let frame_time = labelled_number(&mut t, "frametime", "Frame Time:")?;
        if frame_time <= 0.0 || frame_time > 60.0 {
            return Err(BvhError::Invalid {
                what: "frame time",
                value: format!("{frame_time} s"),
            });
        }
        let expected = frame_count
            .checked_mul(channel_count)
            .filter(|&v| v <= limits.max_values)
            .ok_or(BvhError::TooLarge {
                what: "value count (frames x channels)",
                value: (frame_count as u64).saturating_mul(channel_count as u64),
                limit: limits.max_values as u64,
            })?;
        // Grow with the data actually present, never with the header's claim.
        let mut values = Vec::with_capacity(expected.min(1 << 16));
        while let Some((tok, line)) = t.next() {
            if values.len() == expected {
                return Err(BvhError::FrameCountMismatch {
                    declared: frame_count,
                    channels: channel_count,
                    expected,
                    found: expected + 1,
                });
            }
            values.push(parse_number(tok, line)?);
        }
        if values.len() != expected {
            return Err(BvhError::FrameCountMismatch {
                declared: frame_count,
                channels: channel_count,
                expected,
                found: values.len(),
            });
        }
        Ok(Bvh {
            joints,
            frame_time,
            frame_count,
            channel_count,
            values,
        })
    }

    /// Frames per second declared by the header.
    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time
    }

    /// The values of frame `i` (empty slice past the end).
    pub fn frame(&self, i: usize) -> &[f64] {
        if i >= self.frame_count {
            return &[];
        }
        &self.values[i * self.channel_count..(i + 1) * self.channel_count]
    }

    /// Index of the joint called `name`, if any.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Children of every joint.
    pub fn children(&self) -> Vec<Vec<usize>> {
        let mut c = vec![Vec::new(); self.joints.len()];
        for (i, j) in self.joints.iter().enumerate() {
            if let Some(p) = j.parent {
                c[p].push(i);
            }
        }
        c
    }

    /// Local translation and rotation of `joint` at frame `frame` (zero rotation and the
    /// offset for the rest pose, `frame = None`).
    pub fn local_transform(&self, joint: usize, frame: Option<usize>) -> (DVec3, DQuat) {
        let j = &self.joints[joint];
        let mut t = j.offset;
        let mut r = DQuat::IDENTITY;
        let Some(f) = frame else {
            return (t, r);
        };
        let values = self.frame(f);
        for (k, ch) in j.channels.iter().enumerate() {
            let v = values.get(j.channel_start + k).copied().unwrap_or(0.0);
            match ch {
                Channel::Xposition => t.x = v,
                Channel::Yposition => t.y = v,
                Channel::Zposition => t.z = v,
                Channel::Xrotation => r *= DQuat::from_rotation_x(v.to_radians()),
                Channel::Yrotation => r *= DQuat::from_rotation_y(v.to_radians()),
                Channel::Zrotation => r *= DQuat::from_rotation_z(v.to_radians()),
            }
        }
        (t, r.normalize())
    }

    /// World positions and rotations of all joints at `frame` (`None`: the rest pose, in
    /// which every joint frame is aligned with the world).
    pub fn global_pose(&self, frame: Option<usize>) -> Vec<(DVec3, DQuat)> {
        let mut out: Vec<(DVec3, DQuat)> = Vec::with_capacity(self.joints.len());
        for (i, j) in self.joints.iter().enumerate() {
            let (t, r) = self.local_transform(i, frame);
            let g = match j.parent {
                None => (t, r),
                Some(p) => {
                    let (pp, pr) = out[p];
                    (pp + pr * t, (pr * r).normalize())
                }
            };
            out.push(g);
        }
        out
    }

    /// Writes the file as BVH text (6 decimals, tabs, LF). Joints are written depth-first,
    /// and each frame's values in that same order, so the text is valid whatever order
    /// `joints` and their `channel_start`s are in.
    pub fn to_bvh_string(&self) -> String {
        let mut s = String::with_capacity(self.values.len() * 10 + 4096);
        s.push_str("HIERARCHY\n");
        let children = self.children();
        // Iterative depth-first walk so deep hierarchies cannot overflow the stack.
        enum Step {
            Open(usize, usize),
            Close(usize),
        }
        let mut order = Vec::with_capacity(self.joints.len());
        let mut stack: Vec<Step> = self
            .joints
            .iter()
            .enumerate()
            .filter(|(_, j)| j.parent.is_none())
            .map(|(i, _)| Step::Open(i, 0))
            .rev()
            .collect();
        while let Some(step) = stack.pop() {
            match step {
                Step::Open(i, depth) => {
                    order.push(i);
                    let j = &self.joints[i];
                    let ind = "\t".repeat(depth);
                    let kw = if j.parent.is_none() { "ROOT" } else { "JOINT" };
                    let _ = writeln!(s, "{ind}{kw} {}", j.name);
                    let _ = writeln!(s, "{ind}{{");
                    let _ = writeln!(
                        s,
                        "{ind}\tOFFSET {:.6} {:.6} {:.6}",
                        j.offset.x, j.offset.y, j.offset.z
                    );
                    let names: Vec<&str> = j.channels.iter().map(|c| c.name()).collect();
                    let _ = writeln!(s, "{ind}\tCHANNELS {} {}", names.len(), names.join(" "));
                    if let Some(e) = j.end_site {
                        let _ = writeln!(s, "{ind}\tEnd Site");
                        let _ = writeln!(s, "{ind}\t{{");
                        let _ = writeln!(s, "{ind}\t\tOFFSET {:.6} {:.6} {:.6}", e.x, e.y, e.z);
                        let _ = writeln!(s, "{ind}\t}}");
                    }
                    stack.push(Step::Close(depth));
                    for &c in children[i].iter().rev() {
                        stack.push(Step::Open(c, depth + 1));
                    }
                }
                Step::Close(depth) => {
                    let _ = writeln!(s, "{}}}", "\t".repeat(depth));
                }
            }
        }
        s.push_str("MOTION\n");
        let _ = writeln!(s, "Frames: {}", self.frame_count);
        let _ = writeln!(s, "Frame Time: {:.10}", self.frame_time);
        for f in 0..self.frame_count {
            let row = self.frame(f);
            let mut first = true;
            for &i in &order {
                let j = &self.joints[i];
                for k in 0..j.channels.len() {
                    let v = row.get(j.channel_start + k).copied().unwrap_or(0.0);
                    if !first {
                        s.push(' ');
                    }
                    first = false;
                    // Avoid writing "-0.000000", which some importers dislike.
                    let v = if v.abs() < 5e-7 { 0.0 } else { v };
                    let _ = write!(s, "{v:.6}");
                }
            }
            s.push('\n');
        }
        s
    }
}

/// Reads `Label: value` where the label may be split over tokens (`Frame Time:`) and the
/// colon may be glued to the value (`Frames:42`) or stand alone (`Frames : 42`).
fn labelled_number(
    t: &mut Tokens<'_>,
    label: &'static str,
    display: &'static str,
) -> Result<f64, BvhError> {
    let mut seen = String::new();
    loop {
        let (tok, line) = t.expect(display)?;
        let (head, rest) = match tok.find(':') {
            Some(idx) => (&tok[..idx], Some(&tok[idx + 1..])),
            None => (tok, None),
        };
        seen.push_str(&head.to_ascii_lowercase());
        if !label.starts_with(seen.as_str()) || (rest.is_some() && seen != label) {
            return Err(syntax(
                line,
                format!("expected `{display}`, found `{}`", truncate(tok)),
            ));
        }
        match rest {
            None => continue,
            Some("") => {
                let (v, l) = t.expect(display)?;
                return parse_number(v, l);
            }
            Some(v) => return parse_number(v, line),
        }
    }
}

fn parse_hierarchy(
    t: &mut Tokens<'_>,
    limits: &BvhLimits,
) -> Result<(Vec<BvhJoint>, usize), BvhError> {
    let mut joints: Vec<BvhJoint> = Vec::new();
    let mut channel_count = 0usize;
    let (tok, line) = t.expect("ROOT")?;
    if !tok.eq_ignore_ascii_case("ROOT") {
        return Err(syntax(
            line,
            format!("expected ROOT, found `{}`", truncate(tok)),
        ));
    }
    // Stack of open joints; `None` marks an open End Site.
    let mut stack: Vec<Option<usize>> = Vec::new();
    let name = t.rest_of_line(line);
    if name.is_empty() {
        return Err(syntax(line, "ROOT has no name"));
    }
    joints.push(BvhJoint {
        name,
        parent: None,
        offset: DVec3::ZERO,
        channels: Vec::new(),
        channel_start: 0,
        end_site: None,
    });
    // A joint or End Site just named, waiting for its `{`, with the line it was named on.
    let mut pending: Option<(Option<usize>, usize)> = Some((Some(0), line));
    loop {
        let (tok, line) = t.expect("`}` closing the hierarchy")?;
        if let Some((what, pline)) = pending.take() {
            if tok != "{" {
                return Err(syntax(
                    line,
                    format!(
                        "expected `{{` after the joint or End Site named on line {pline}, \
                         found `{}`",
                        truncate(tok)
                    ),
                ));
            }
            stack.push(what);
            continue;
        }
        let upper = tok.to_ascii_uppercase();
        match upper.as_str() {
            "}" => {
                stack.pop();
                if stack.is_empty() {
                    break;
                }
            }
            "OFFSET" => {
                let x = t.number("OFFSET x")?;
                let y = t.number("OFFSET y")?;
                let z = t.number("OFFSET z")?;
                let v = DVec3::new(x, y, z);
                match stack.last().copied().flatten() {
                    Some(j) => joints[j].offset = v,
                    None => {
                        // Inside an End Site: belongs to the nearest open joint.
                        let owner = stack.iter().rev().find_map(|s| *s);
                        match owner {
                            Some(j) => joints[j].end_site = Some(v),
                            None => return Err(syntax(line, "OFFSET outside any joint")),
                        }
                    }
                }
            }
            "CHANNELS" => {
                let Some(Some(j)) = stack.last().copied() else {
                    return Err(syntax(line, "CHANNELS outside a joint"));
                };
                let n = t.number("channel count")?;
                if n.fract() != 0.0 || !(0.0..=6.0).contains(&n) {
                    return Err(syntax(
                        line,
                        format!("channel count must be 0 to 6, found {n}"),
                    ));
                }
                let mut chans = Vec::with_capacity(n as usize);
                for _ in 0..n as usize {
                    let (c, l) = t.expect("channel name")?;
                    let ch = Channel::parse(c)
                        .ok_or_else(|| syntax(l, format!("unknown channel `{}`", truncate(c))))?;
                    if chans.contains(&ch) {
                        return Err(syntax(l, format!("channel {} listed twice", ch.name())));
                    }
                    chans.push(ch);
                }
                if !joints[j].channels.is_empty() {
                    return Err(syntax(line, "second CHANNELS line for one joint"));
                }
                joints[j].channel_start = channel_count;
                channel_count += chans.len();
                joints[j].channels = chans;
            }
            "JOINT" => {
                let Some(Some(parent)) = stack.last().copied() else {
                    return Err(syntax(line, "JOINT outside a joint"));
                };
                if joints.len() >= limits.max_joints {
                    return Err(BvhError::TooLarge {
                        what: "joint count",
                        value: joints.len() as u64 + 1,
                        limit: limits.max_joints as u64,
                    });
                }
                let name = t.rest_of_line(line);
                if name.is_empty() {
                    return Err(syntax(line, "JOINT has no name"));
                }
                joints.push(BvhJoint {
                    name,
                    parent: Some(parent),
                    offset: DVec3::ZERO,
                    channels: Vec::new(),
                    channel_start: channel_count,
                    end_site: None,
                });
                pending = Some((Some(joints.len() - 1), line));
            }
            "END" => {
                if !matches!(stack.last(), Some(Some(_))) {
                    return Err(syntax(line, "End Site outside a joint"));
                }
                let _ = t.rest_of_line(line); // "Site"
                pending = Some((None, line));
            }
            "ROOT" => return Err(syntax(line, "more than one ROOT is not supported")),
            "MOTION" => return Err(syntax(line, "MOTION before the hierarchy was closed")),
            _ => {
                return Err(syntax(
                    line,
                    format!("unexpected `{}` in the hierarchy", truncate(tok)),
                ));
            }
        }
    }
    Ok((joints, channel_count))
}
