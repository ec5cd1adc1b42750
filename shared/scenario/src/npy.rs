//! NumPy's `.npy` array files, as the rasters use them: one plain `float32` or `uint8` array
//! of shape `(height, width)` in C order.
//!
//! A file is a preamble (`\x93NUMPY`, a major and a minor version byte, the header's length:
//! 2 bytes little-endian in version 1, 4 in versions 2 and 3), the header, then the array's
//! bytes. The header is a Python dict literal with exactly the keys `descr`, `fortran_order`
//! and `shape`, as NumPy writes it: `{'descr': '<f4', 'fortran_order': False, 'shape': (6,
//! 8), }`, padded with spaces to a multiple of 64 bytes and ending in a newline.
//!
//! Written here rather than taken from a crate because the rasters need only this subset,
//! and a reader of files a user brings must not trust them: the header's length is checked
//! against [`MAX_HEADER`] and read as far as the file goes (a 4 GiB claim in a small file
//! allocates nothing), the header is parsed in one pass from left to right with no
//! recursion (its time is linear in its length, whatever it nests), every integer is
//! checked to fit in 64 bits, and the data read is sized by the scenario's grid, never by
//! the header. The fuzz target `raster_npy` and `tests/prop_raster.rs` hold it to that;
//! `tests/scenario/raster.rs` reads files NumPy wrote and checks that [`write`] writes the
//! bytes NumPy writes.

use std::io::{Read, Write};

/// Longest header accepted, bytes (NumPy itself refuses more than 10 000 unless told
/// otherwise).
pub(crate) const MAX_HEADER: u64 = 1 << 16;

/// What an `.npy` header says about its array.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Header {
    /// The dtype's array-protocol string, e.g. `<f4` (little-endian float32) or `|u1`.
    pub descr: String,
    /// Whether the data is in column-major (Fortran) order.
    pub fortran_order: bool,
    /// The array's dimensions, outermost first.
    pub shape: Vec<u64>,
}

/// Reads the preamble and header of an `.npy` file, leaving `reader` at the first byte of
/// the data. The error is a sentence naming what is wrong.
pub(crate) fn read_header(reader: &mut impl Read) -> Result<Header, String> {
    let mut preamble = [0u8; 8];
    read_exact(reader, &mut preamble, "the preamble")?;
    if &preamble[..6] != b"\x93NUMPY" {
        return Err("it does not start with the .npy magic bytes \\x93NUMPY".into());
    }
    let (major, minor) = (preamble[6], preamble[7]);
    let header_len = match major {
        1 => {
            let mut len = [0u8; 2];
            read_exact(reader, &mut len, "the header length")?;
            u64::from(u16::from_le_bytes(len))
        }
        2 | 3 => {
            let mut len = [0u8; 4];
            read_exact(reader, &mut len, "the header length")?;
            u64::from(u32::from_le_bytes(len))
        }
        _ => return Err(format!("format version {major}.{minor} is not supported (1.0, 2.0 and 3.0 are)")),
    };
    if header_len > MAX_HEADER {
        return Err(format!("the header claims {header_len} bytes, at most {MAX_HEADER} are accepted"));
    }
    // Grows with what the file holds, not with what the length field claims.
    let mut header = Vec::new();
    reader.take(header_len).read_to_end(&mut header).map_err(|e| format!("cannot read the header: {e}"))?;
    if header.len() as u64 != header_len {
        return Err(format!("the header claims {header_len} bytes, the file ends after {}", header.len()));
    }
    parse_header(&header)
}

fn read_exact(reader: &mut impl Read, buf: &mut [u8], what: &str) -> Result<(), String> {
    reader.read_exact(buf).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => format!("the file ends inside {what}"),
        _ => format!("cannot read {what}: {e}"),
    })
}

/// Parses a header's dict literal (the bytes after the preamble).
pub(crate) fn parse_header(text: &[u8]) -> Result<Header, String> {
    let mut p = Parser { text, at: 0 };
    p.skip_space();
    if !p.eat(b'{') {
        return Err(match p.peek() {
            None => "the header is empty, not a Python dict literal".into(),
            Some(_) => p.unexpected("'{', the start of a Python dict literal"),
        });
    }
    let (mut descr, mut fortran_order, mut shape) = (None, None, None);
    loop {
        p.skip_space();
        if p.eat(b'}') {
            break;
        }
        let key = p.string("a key")?;
        p.skip_space();
        p.expect(b':', "':' after a key")?;
        p.skip_space();
        match key {
            "descr" if descr.is_none() => {
                if p.peek() == Some(b'[') {
                    return Err("its dtype is structured (a list of fields); a raster is a plain float32 or uint8 array".into());
                }
                descr = Some(p.string("the dtype ('descr')")?.to_string());
            }
            "fortran_order" if fortran_order.is_none() => fortran_order = Some(p.boolean()?),
            "shape" if shape.is_none() => shape = Some(p.tuple()?),
            "descr" | "fortran_order" | "shape" => return Err(format!("the header gives '{key}' twice")),
            other => {
                return Err(format!(
                    "the header has a key '{other}' (only 'descr', 'fortran_order' and 'shape' belong there)"
                ));
            }
        }
        p.skip_space();
        if p.eat(b',') {
            continue;
        }
        p.expect(b'}', "',' or '}' after a value")?;
        break;
    }
    p.skip_space();
    if p.at != text.len() {
        return Err(format!("the header goes on after its dict (at byte {})", p.at));
    }
    let missing = |key: &str| format!("the header has no '{key}'");
    Ok(Header {
        descr: descr.ok_or_else(|| missing("descr"))?,
        fortran_order: fortran_order.ok_or_else(|| missing("fortran_order"))?,
        shape: shape.ok_or_else(|| missing("shape"))?,
    })
}

/// A cursor over a header's bytes.
struct Parser<'a> {
    text: &'a [u8],
    at: usize,
}

impl<'a> Parser<'a> {
    fn peek(&self) -> Option<u8> {
        self.text.get(self.at).copied()
    }

    fn skip_space(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            self.at += 1;
        }
    }

    fn eat(&mut self, byte: u8) -> bool {
        let found = self.peek() == Some(byte);
        if found {
            self.at += 1;
        }
        found
    }

    fn expect(&mut self, byte: u8, what: &str) -> Result<(), String> {
        if self.eat(byte) { Ok(()) } else { Err(self.unexpected(what)) }
    }

    fn unexpected(&self, wanted: &str) -> String {
        match self.peek() {
            Some(b) if b.is_ascii_graphic() => {
                format!("the header has '{}' at byte {} where it needs {wanted}", b as char, self.at)
            }
            Some(b) => format!("the header has byte 0x{b:02x} at byte {} where it needs {wanted}", self.at),
            None => format!("the header ends where it needs {wanted}"),
        }
    }

    /// A quoted string without escapes (a dtype string or a key never has one).
    fn string(&mut self, what: &str) -> Result<&'a str, String> {
        let quote = match self.peek() {
            Some(q @ (b'\'' | b'"')) => q,
            _ => return Err(self.unexpected(&format!("{what}, a quoted string"))),
        };
        let start = self.at + 1;
        let len = self.text[start..]
            .iter()
            .position(|&b| b == quote || b == b'\\')
            .ok_or_else(|| format!("the header ends inside {what}"))?;
        if self.text[start + len] == b'\\' {
            return Err(format!("{what} holds an escape ('\\'), which no dtype or key has"));
        }
        self.at = start + len + 1;
        std::str::from_utf8(&self.text[start..start + len]).map_err(|_| format!("{what} is not text"))
    }

    fn boolean(&mut self) -> Result<bool, String> {
        for (word, value) in [(&b"True"[..], true), (&b"False"[..], false)] {
            if self.text[self.at..].starts_with(word) {
                self.at += word.len();
                return Ok(value);
            }
        }
        Err(self.unexpected("True or False for 'fortran_order'"))
    }

    /// A tuple of non-negative integers: `()`, `(n,)`, `(n, m)`, ... (Python's; a
    /// one-element tuple has its comma). An integer may end in `L` (Python 2's long).
    fn tuple(&mut self) -> Result<Vec<u64>, String> {
        self.expect(b'(', "a tuple of integers for 'shape'")?;
        let mut dims = Vec::new();
        let mut trailing_comma = false;
        loop {
            self.skip_space();
            if self.eat(b')') {
                break;
            }
            dims.push(self.integer()?);
            self.skip_space();
            trailing_comma = self.eat(b',');
            if !trailing_comma {
                self.expect(b')', "',' or ')' in 'shape'")?;
                break;
            }
        }
        if dims.len() == 1 && !trailing_comma {
            return Err(
                "'shape' is a number in parentheses, not a tuple (a one-element tuple is '(n,)')".into()
            );
        }
        Ok(dims)
    }

    fn integer(&mut self) -> Result<u64, String> {
        let start = self.at;
        while matches!(self.peek(), Some(b'0'..=b'9')) {
            self.at += 1;
        }
        if self.at == start {
            return Err(self.unexpected("a non-negative integer in 'shape'"));
        }
        let digits = std::str::from_utf8(&self.text[start..self.at]).map_err(|e| e.to_string())?;
        let value = digits
            .parse::<u64>()
            .map_err(|_| format!("a dimension of 'shape' ({digits}) does not fit in 64 bits"))?;
        self.eat(b'L');
        Ok(value)
    }
}

/// Writes the preamble and header of a version 1.0 `.npy` file of a C-ordered array with
/// dtype `descr` and shape `shape`: what `numpy.save` writes before the array's bytes, which
/// the caller writes next.
pub(crate) fn write_header(out: &mut impl Write, descr: &str, shape: &[u64]) -> std::io::Result<()> {
    let dims: Vec<String> = shape.iter().map(u64::to_string).collect();
    let shape_text = match dims.as_slice() {
        [one] => format!("({one},)"),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}");
    // Magic (6), version (2), length (2) and the header with its newline: a multiple of 64.
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let len = u16::try_from(header.len()).map_err(|_| {
        std::io::Error::new(std::io::ErrorKind::InvalidInput, "the .npy header exceeds 65535 bytes")
    })?;
    out.write_all(b"\x93NUMPY\x01\x00")?;
    out.write_all(&len.to_le_bytes())?;
    out.write_all(header.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(text: &str) -> Result<Header, String> {
        parse_header(text.as_bytes())
    }

    #[test]
    fn numpy_forms_parse() {
        let plain = Header { descr: "<f4".into(), fortran_order: false, shape: vec![6, 8] };
        assert_eq!(
            header("{'descr': '<f4', 'fortran_order': False, 'shape': (6, 8), }      \n"),
            Ok(plain.clone())
        );
        assert_eq!(header("{\"shape\":(6,8),\"descr\":\"<f4\",\"fortran_order\":False}"), Ok(plain));
        let h = header("{'descr': '|u1', 'fortran_order': True, 'shape': (12L,), }").expect("parses");
        assert_eq!((h.descr.as_str(), h.fortran_order, h.shape), ("|u1", true, vec![12]));
        assert_eq!(
            header("{'descr': '<f4', 'fortran_order': False, 'shape': ()}").expect("scalar").shape,
            vec![]
        );
    }

    #[test]
    fn malformed_headers_say_what_is_wrong() {
        let cases = [
            ("", "empty"),
            ("[{'descr': '<f4'}]", "has '[' at byte 0 where it needs '{'"),
            ("{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (6, 8)}", "structured"),
            ("{'descr': '<f4', 'fortran_order': False}", "no 'shape'"),
            ("{'descr': '<f4', 'descr': '<f4'}", "twice"),
            ("{'descr': '<f4', 'fortran_order': 0, 'shape': (1,)}", "True or False"),
            ("{'descr': '<f4', 'fortran_order': False, 'shape': (6)}", "not a tuple"),
            ("{'descr': '<f4', 'fortran_order': False, 'shape': (-6, 8)}", "non-negative integer"),
            ("{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999, 8)}", "64 bits"),
            ("{'descr': '<f\\x34', 'fortran_order': False, 'shape': (6, 8)}", "escape"),
            ("{'descr': '<f4', 'order': 'C'}", "key 'order'"),
            ("{'descr': '<f4', 'fortran_order': False, 'shape': (6, 8)} x", "goes on after"),
            ("{'descr': '<f4", "ends inside"),
        ];
        for (text, wanted) in cases {
            let e = header(text).expect_err(text);
            assert!(e.contains(wanted), "{text}: {e}");
        }
    }

    #[test]
    fn preamble_checks() {
        let read = |bytes: &[u8]| read_header(&mut &bytes[..]);
        assert!(read(b"\x93NUMPY\x01").expect_err("short").contains("ends inside the preamble"));
        assert!(read(b"PK\x03\x04zip file").expect_err("magic").contains("magic"));
        assert!(read(b"\x93NUMPY\x04\x00\x10\x00").expect_err("version").contains("version 4.0"));
        let liar = b"\x93NUMPY\x02\x00\xff\xff\xff\xff{}";
        assert!(read(liar).expect_err("long").contains("at most 65536"));
        let short = b"\x93NUMPY\x03\x00\x00\x01\x00\x00{'descr': '<f4'}";
        assert!(read(short).expect_err("short").contains("the file ends after 16"));
    }

    #[test]
    fn written_headers_read_back() {
        let mut file = Vec::new();
        write_header(&mut file, "<f4", &[3, 4]).expect("write");
        file.extend_from_slice(&[0; 48]);
        assert_eq!((file.len() - 48) % 64, 0);
        let mut reader = &file[..];
        let h = read_header(&mut reader).expect("read");
        assert_eq!(h, Header { descr: "<f4".into(), fortran_order: false, shape: vec![3, 4] });
        assert_eq!(reader.len(), 48, "the reader is left at the data");
    }
}
