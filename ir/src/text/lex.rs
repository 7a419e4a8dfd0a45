//! The `.s2ir` lexer: a streaming tokenizer that tracks line and column.

use std::fmt;

/// A token of the text format.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Tok {
    /// A bare word.
    Ident(String),
    /// A number as written (integer or float); the parser converts it to the target type so
    /// that `f32` elements are parsed directly as `f32`, with one correct rounding.
    Number(String),
    /// A quoted string, unescaped.
    Str(String),
    /// `%12`, optionally `%12.3`.
    Value(u32, Option<u16>),
    /// Punctuation: `= , : ( ) [ ] { } < > @ #`.
    Punct(char),
    /// End of input.
    Eof,
}

impl fmt::Display for Tok {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Tok::Ident(s) => write!(f, "`{s}`"),
            Tok::Number(s) => write!(f, "number `{s}`"),
            Tok::Str(s) => write!(f, "string {s:?}"),
            Tok::Value(n, None) => write!(f, "`%{n}`"),
            Tok::Value(n, Some(p)) => write!(f, "`%{n}.{p}`"),
            Tok::Punct(c) => write!(f, "`{c}`"),
            Tok::Eof => f.write_str("end of input"),
        }
    }
}

/// A position in the source, 1-based.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pos {
    /// Line, starting at 1.
    pub line: u32,
    /// Column in characters, starting at 1.
    pub col: u32,
}

pub(crate) struct Lexer<'a> {
    src: &'a str,
    at: usize,
    line: u32,
    col: u32,
    peeked: Option<(Pos, Result<Tok, String>)>,
}

impl<'a> Lexer<'a> {
    pub(crate) fn new(src: &'a str) -> Lexer<'a> {
        Lexer { src, at: 0, line: 1, col: 1, peeked: None }
    }

    /// The next token without consuming it.
    pub(crate) fn peek(&mut self) -> (Pos, Result<&Tok, &String>) {
        if self.peeked.is_none() {
            let t = self.lex();
            self.peeked = Some(t);
        }
        let (pos, tok) = self.peeked.as_ref().expect("just filled");
        (*pos, tok.as_ref())
    }

    /// Consumes and returns the next token; an error is a lexical error at its position.
    pub(crate) fn next(&mut self) -> (Pos, Result<Tok, String>) {
        match self.peeked.take() {
            Some(t) => t,
            None => self.lex(),
        }
    }

    fn bump(&mut self) -> Option<char> {
        let c = self.src[self.at..].chars().next()?;
        self.at += c.len_utf8();
        if c == '\n' {
            self.line += 1;
            self.col = 1;
        } else {
            self.col += 1;
        }
        Some(c)
    }

    fn cur(&self) -> Option<char> {
        self.src[self.at..].chars().next()
    }

    fn skip_trivia(&mut self) {
        loop {
            match self.cur() {
                Some(c) if c.is_whitespace() => {
                    self.bump();
                }
                Some('/') if self.src[self.at..].starts_with("//") => {
                    while let Some(c) = self.cur() {
                        if c == '\n' {
                            break;
                        }
                        self.bump();
                    }
                }
                _ => return,
            }
        }
    }

    fn lex(&mut self) -> (Pos, Result<Tok, String>) {
        self.skip_trivia();
        let pos = Pos { line: self.line, col: self.col };
        let Some(c) = self.cur() else {
            return (pos, Ok(Tok::Eof));
        };
        let tok = match c {
            '%' => self.lex_value(),
            '"' => self.lex_string(),
            '-' | '0'..='9' => Ok(self.lex_number()),
            c if c.is_alphabetic() || c == '_' => {
                let word = self.take_while(|c| c.is_alphanumeric() || c == '_');
                // `nan:0x7fc00001` spells a NaN with its payload; keep it one token.
                if word == "nan" && self.cur() == Some(':') {
                    self.bump();
                    let payload = self.take_while(|c| c.is_ascii_alphanumeric());
                    Ok(Tok::Number(format!("nan:{payload}")))
                } else {
                    Ok(Tok::Ident(word))
                }
            }
            '=' | ',' | ':' | '(' | ')' | '[' | ']' | '{' | '}' | '<' | '>' | '@' | '#' => {
                self.bump();
                Ok(Tok::Punct(c))
            }
            other => {
                self.bump();
                Err(format!("unexpected character {other:?}"))
            }
        };
        (pos, tok)
    }

    fn take_while(&mut self, keep: impl Fn(char) -> bool) -> String {
        let start = self.at;
        while let Some(c) = self.cur() {
            if !keep(c) {
                break;
            }
            self.bump();
        }
        self.src[start..self.at].to_string()
    }

    fn lex_value(&mut self) -> Result<Tok, String> {
        self.bump();
        let digits = self.take_while(|c| c.is_ascii_digit());
        let node = digits.parse::<u32>().map_err(|_| format!("expected a node number after `%`, found {digits:?}"))?;
        if self.cur() == Some('.') {
            self.bump();
            let port = self.take_while(|c| c.is_ascii_digit());
            let port = port.parse::<u16>().map_err(|_| format!("expected a port number after `%{node}.`"))?;
            return Ok(Tok::Value(node, Some(port)));
        }
        Ok(Tok::Value(node, None))
    }

    fn lex_number(&mut self) -> Tok {
        let start = self.at;
        if self.cur() == Some('-') {
            self.bump();
            // `-inf` is a number too.
            if self.src[self.at..].starts_with("inf") {
                self.bump();
                self.bump();
                self.bump();
                return Tok::Number("-inf".into());
            }
        }
        self.take_while(|c| c.is_ascii_digit());
        if self.cur() == Some('.') {
            self.bump();
            self.take_while(|c| c.is_ascii_digit());
        }
        if matches!(self.cur(), Some('e' | 'E')) {
            self.bump();
            if matches!(self.cur(), Some('+' | '-')) {
                self.bump();
            }
            self.take_while(|c| c.is_ascii_digit());
        }
        Tok::Number(self.src[start..self.at].to_string())
    }

    fn lex_string(&mut self) -> Result<Tok, String> {
        self.bump();
        let mut out = String::new();
        loop {
            match self.bump() {
                None => return Err("unterminated string".into()),
                Some('"') => return Ok(Tok::Str(out)),
                Some('\\') => match self.bump() {
                    Some('n') => out.push('\n'),
                    Some('t') => out.push('\t'),
                    Some('r') => out.push('\r'),
                    Some('0') => out.push('\0'),
                    Some('\\') => out.push('\\'),
                    Some('"') => out.push('"'),
                    Some('u') => out.push(self.lex_unicode_escape()?),
                    Some(c) => return Err(format!("unknown escape `\\{c}` in string")),
                    None => return Err("unterminated string".into()),
                },
                Some(c) => out.push(c),
            }
        }
    }

    fn lex_unicode_escape(&mut self) -> Result<char, String> {
        if self.bump() != Some('{') {
            return Err("expected `{` after `\\u`".into());
        }
        let hex = self.take_while(|c| c.is_ascii_hexdigit());
        if self.bump() != Some('}') {
            return Err("expected `}` to close `\\u{...}`".into());
        }
        u32::from_str_radix(&hex, 16)
            .ok()
            .and_then(char::from_u32)
            .ok_or_else(|| format!("`\\u{{{hex}}}` is not a character"))
    }
}

/// Writes `s` as a quoted string literal that the lexer reads back unchanged.
pub(crate) fn quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            c if c.is_control() => out.push_str(&format!("\\u{{{:x}}}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Whether `s` can be written as a bare identifier.
pub(crate) fn is_ident(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_alphabetic() || c == '_')
        && chars.all(|c| c.is_alphanumeric() || c == '_')
        && !matches!(s, "true" | "false" | "inf" | "nan" | "tensor")
}
