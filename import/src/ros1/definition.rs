//! ROS 1 message definitions (a connection's `message_definition`) parsed
//! into types, and those types written out as ROS 2 `.msg` text.
//!
//! A ROS 1 definition is the type's own `.msg` text followed by every type it
//! uses, each after a line of 80 `=` and a line `MSG: pkg/Type`. Field types
//! resolve as ROS 1 resolves them: `Header` alone is `std_msgs/Header`, any
//! other unqualified name is in the package of the type that names it.

use std::collections::{HashMap, HashSet};

/// Deepest nesting of message types accepted (a definition is untrusted).
const MAX_TYPE_DEPTH: usize = 32;
/// Most distinct message types one definition may bring.
const MAX_TYPES: usize = 1024;
/// Longest fixed-size array accepted in a definition.
const MAX_FIXED_ARRAY: usize = 1 << 28;

/// A fixed-size primitive, by its ROS 2 type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Primitive {
    Bool,
    Int8,
    Uint8,
    Int16,
    Uint16,
    Int32,
    Uint32,
    Int64,
    Uint64,
    Float32,
    Float64,
}

impl Primitive {
    /// Bytes it takes, in ROS 1 and CDR alike (CDR aligns it to this too).
    pub(crate) fn size(self) -> usize {
        match self {
            Self::Bool | Self::Int8 | Self::Uint8 => 1,
            Self::Int16 | Self::Uint16 => 2,
            Self::Int32 | Self::Uint32 | Self::Float32 => 4,
            Self::Int64 | Self::Uint64 | Self::Float64 => 8,
        }
    }

    fn ros2_name(self) -> &'static str {
        match self {
            Self::Bool => "bool",
            Self::Int8 => "int8",
            Self::Uint8 => "uint8",
            Self::Int16 => "int16",
            Self::Uint16 => "uint16",
            Self::Int32 => "int32",
            Self::Uint32 => "uint32",
            Self::Int64 => "int64",
            Self::Uint64 => "uint64",
            Self::Float32 => "float32",
            Self::Float64 => "float64",
        }
    }

    /// The ROS 1 primitive named `name` (`char` is `uint8`, `byte` is `int8`,
    /// as ROS 1 treats them).
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "bool" => Self::Bool,
            "int8" | "byte" => Self::Int8,
            "uint8" | "char" => Self::Uint8,
            "int16" => Self::Int16,
            "uint16" => Self::Uint16,
            "int32" => Self::Int32,
            "uint32" => Self::Uint32,
            "int64" => Self::Int64,
            "uint64" => Self::Uint64,
            "float32" => Self::Float32,
            "float64" => Self::Float64,
            _ => return None,
        })
    }
}

/// What one element of a field is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Base {
    Primitive(Primitive),
    String,
    /// ROS 1 `time` → `builtin_interfaces/Time`.
    Time,
    /// ROS 1 `duration` → `builtin_interfaces/Duration`.
    Duration,
    /// A message type: index into [`Definitions::types`].
    Message(usize),
}

/// Whether, and how, a field is an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Array {
    Single,
    Fixed(usize),
    Variable,
}

/// One data field.
#[derive(Debug, Clone)]
pub(crate) struct Field {
    /// Its ROS 1 name (what errors name).
    pub(crate) name: String,
    /// Its ROS 2 name (`D` → `d`, `camelCase` → `camel_case`).
    pub(crate) ros2_name: String,
    pub(crate) base: Base,
    pub(crate) array: Array,
    /// Read from ROS 1 and not written to ROS 2 (`std_msgs/Header`'s `seq`).
    pub(crate) dropped: bool,
}

/// One line of a type, in its order: a field or a constant.
#[derive(Debug, Clone)]
enum Entry {
    Field(usize),
    Constant {
        primitive: Option<Primitive>,
        name: String,
        value: String,
    },
}

/// One message type.
#[derive(Debug, Clone)]
pub(crate) struct MessageType {
    /// `pkg/Type`.
    pub(crate) name: String,
    pub(crate) fields: Vec<Field>,
    entries: Vec<Entry>,
    /// Fewest ROS 1 bytes a value of it takes.
    pub(crate) min_ros1_size: usize,
    /// True when the ROS 2 type has no fields (CDR then holds one dummy byte).
    pub(crate) empty_in_ros2: bool,
}

/// A type named in the ROS 2 schema's dependency list, in first-use order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dependency {
    Message(usize),
    Time,
    Duration,
}

/// A parsed definition: the root type first, then what it uses.
#[derive(Debug, Clone)]
pub(crate) struct Definitions {
    pub(crate) types: Vec<MessageType>,
    order: Vec<Dependency>,
}

/// A field line before its type is resolved.
struct RawField {
    type_name: String,
    array: Array,
    name: String,
}

enum RawEntry {
    Field(RawField),
    Constant {
        type_name: String,
        name: String,
        value: String,
    },
}

/// `pkg/Type` from `pkg/Type` or `pkg/msg/Type`, checked.
pub(crate) fn normalise_type_name(name: &str) -> Result<String, String> {
    let parts: Vec<&str> = name.split('/').collect();
    let (package, type_name) = match parts.as_slice() {
        [package, type_name] | [package, "msg", type_name] => (*package, *type_name),
        _ => {
            return Err(format!(
                "`{name}` is not a message type name (expected `package/Type`)"
            ));
        }
    };
    if !is_identifier(package) || !is_identifier(type_name) {
        return Err(format!(
            "`{name}` is not a message type name (expected `package/Type`)"
        ));
    }
    Ok(format!("{package}/{type_name}"))
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

fn is_separator(line: &str) -> bool {
    let line = line.trim();
    line.len() >= 40 && line.bytes().all(|b| b == b'=')
}

/// The definition's sections, `(pkg/Type, text)`, the root's first.
fn split_sections<'a>(root: &str, definition: &'a str) -> Result<Vec<(String, &'a str)>, String> {
    let mut sections = Vec::new();
    let mut name = root.to_owned();
    let mut start = 0;
    let mut offset = 0;
    let mut lines = definition.split_inclusive('\n').peekable();
    while let Some(line) = lines.next() {
        let line_start = offset;
        offset += line.len();
        if !is_separator(line) {
            continue;
        }
        sections.push((name, &definition[start..line_start]));
        let Some(msg_line) = lines.next() else {
            return Err("the definition ends with a separator line and no `MSG:` line".into());
        };
        offset += msg_line.len();
        let Some(dependency) = msg_line.trim().strip_prefix("MSG:") else {
            return Err(format!(
                "expected `MSG: package/Type` after a separator line, found `{}`",
                msg_line.trim()
            ));
        };
        name = normalise_type_name(dependency.trim())?;
        start = offset;
    }
    sections.push((name, &definition[start..]));
    Ok(sections)
}

/// The type token's element type and array kind: `float64[9]` → (`float64`, Fixed(9)).
fn parse_type_token(token: &str) -> Result<(&str, Array), String> {
    let Some(open) = token.find('[') else {
        return Ok((token, Array::Single));
    };
    let Some(inside) = token[open + 1..].strip_suffix(']') else {
        return Err(format!("malformed array type `{token}`"));
    };
    let array = if inside.is_empty() {
        Array::Variable
    } else {
        let n: usize = inside
            .parse()
            .map_err(|_| format!("malformed array size in `{token}`"))?;
        if n == 0 || n > MAX_FIXED_ARRAY {
            return Err(format!(
                "array size {n} in `{token}` is outside 1…{MAX_FIXED_ARRAY}"
            ));
        }
        Array::Fixed(n)
    };
    Ok((&token[..open], array))
}

fn parse_section(type_name: &str, text: &str) -> Result<Vec<RawEntry>, String> {
    let mut entries = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = || format!("{type_name}, line {}", number + 1);
        let (token, rest) = line
            .split_once(|c: char| c.is_ascii_whitespace())
            .ok_or_else(|| format!("{}: `{line}` has a type and no name", at()))?;
        let (element, array) = parse_type_token(token).map_err(|e| format!("{}: {e}", at()))?;
        let equals = rest.find('=');
        let hash = rest.find('#');
        let is_constant = match (equals, hash) {
            (Some(e), Some(h)) => e < h,
            (Some(_), None) => true,
            _ => false,
        };
        if is_constant {
            let e = equals.expect("is_constant implies an `=`");
            let name = rest[..e].trim();
            let raw_value = &rest[e + 1..];
            // ROS 1 keeps everything after `=` in a string constant, `#` included.
            let value = if element == "string" {
                raw_value.trim()
            } else {
                raw_value.split('#').next().unwrap_or_default().trim()
            };
            if array != Array::Single || !is_identifier(name) {
                return Err(format!("{}: malformed constant `{line}`", at()));
            }
            entries.push(RawEntry::Constant {
                type_name: element.to_owned(),
                name: name.to_owned(),
                value: value.to_owned(),
            });
        } else {
            let name = rest.split('#').next().unwrap_or_default().trim();
            if !is_identifier(name) {
                return Err(format!("{}: malformed field `{line}`", at()));
            }
            entries.push(RawEntry::Field(RawField {
                type_name: element.to_owned(),
                array,
                name: name.to_owned(),
            }));
        }
    }
    Ok(entries)
}

/// ROS 2's field-name form: lower case, words split by `_`.
fn ros2_field_name(name: &str) -> String {
    let chars: Vec<char> = name.chars().collect();
    let mut out = String::with_capacity(name.len() + 4);
    for (i, &c) in chars.iter().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            let prev = chars[i - 1];
            let next_lower = chars.get(i + 1).is_some_and(char::is_ascii_lowercase);
            if prev.is_ascii_lowercase()
                || prev.is_ascii_digit()
                || (prev.is_ascii_uppercase() && next_lower)
            {
                out.push('_');
            }
        }
        out.push(c.to_ascii_lowercase());
    }
    out
}

struct Resolver<'a> {
    sections: HashMap<String, &'a str>,
    index: HashMap<String, usize>,
    in_progress: HashSet<String>,
    types: Vec<Option<MessageType>>,
    order: Vec<Dependency>,
}

impl Resolver<'_> {
    fn resolve(&mut self, name: &str, used_by: &str, depth: usize) -> Result<usize, String> {
        if self.in_progress.contains(name) {
            return Err(format!(
                "type `{name}` contains itself (through `{used_by}`)"
            ));
        }
        if let Some(&i) = self.index.get(name) {
            return Ok(i);
        }
        if depth >= MAX_TYPE_DEPTH {
            return Err(format!(
                "types nest deeper than {MAX_TYPE_DEPTH} levels (at `{name}`)"
            ));
        }
        if self.types.len() >= MAX_TYPES {
            return Err(format!("the definition uses more than {MAX_TYPES} types"));
        }
        let Some(&text) = self.sections.get(name) else {
            return Err(format!(
                "the definition does not include `{name}`, which `{used_by}` uses"
            ));
        };
        let raw = parse_section(name, text)?;
        let me = self.types.len();
        self.types.push(None);
        self.index.insert(name.to_owned(), me);
        self.in_progress.insert(name.to_owned());
        self.order.push(Dependency::Message(me));

        let package = name.split('/').next().unwrap_or_default();
        let is_header = name == "std_msgs/Header";
        let mut fields = Vec::new();
        let mut entries = Vec::new();
        for raw_entry in raw {
            match raw_entry {
                RawEntry::Constant {
                    type_name,
                    name: constant,
                    value,
                } => {
                    let primitive = match type_name.as_str() {
                        "string" => None,
                        other => Some(Primitive::parse(other).ok_or_else(|| {
                            format!("{name}: constant `{constant}` has type `{other}`, which is not a primitive")
                        })?),
                    };
                    entries.push(Entry::Constant {
                        primitive,
                        name: constant,
                        value,
                    });
                }
                RawEntry::Field(field) => {
                    let base = match field.type_name.as_str() {
                        "string" => Base::String,
                        "time" => {
                            self.note(Dependency::Time);
                            Base::Time
                        }
                        "duration" => {
                            self.note(Dependency::Duration);
                            Base::Duration
                        }
                        other => {
                            if let Some(p) = Primitive::parse(other) {
                                Base::Primitive(p)
                            } else {
                                let full = if other == "Header" {
                                    "std_msgs/Header".to_owned()
                                } else if other.contains('/') {
                                    normalise_type_name(other)
                                        .map_err(|e| format!("{name}: {e}"))?
                                } else if is_identifier(other) {
                                    format!("{package}/{other}")
                                } else {
                                    return Err(format!(
                                        "{name}: field `{}` has malformed type `{other}`",
                                        field.name
                                    ));
                                };
                                Base::Message(self.resolve(&full, name, depth + 1)?)
                            }
                        }
                    };
                    let dropped = is_header
                        && field.name == "seq"
                        && base == Base::Primitive(Primitive::Uint32)
                        && field.array == Array::Single;
                    entries.push(Entry::Field(fields.len()));
                    fields.push(Field {
                        ros2_name: ros2_field_name(&field.name),
                        name: field.name,
                        base,
                        array: field.array,
                        dropped,
                    });
                }
            }
        }
        // Keep ROS 1's names where lower-casing would make two fields one.
        let distinct: HashSet<&str> = fields.iter().map(|f| f.ros2_name.as_str()).collect();
        if distinct.len() != fields.len() {
            for f in &mut fields {
                f.ros2_name.clone_from(&f.name);
            }
        }
        let min_ros1_size = fields
            .iter()
            .map(|f| self.min_field_size(f))
            .fold(0usize, usize::saturating_add);
        let empty_in_ros2 = fields.iter().all(|f| f.dropped);
        self.in_progress.remove(name);
        self.types[me] = Some(MessageType {
            name: name.to_owned(),
            fields,
            entries,
            min_ros1_size,
            empty_in_ros2,
        });
        Ok(me)
    }

    fn note(&mut self, dependency: Dependency) {
        if !self.order.contains(&dependency) {
            self.order.push(dependency);
        }
    }

    fn min_field_size(&self, field: &Field) -> usize {
        let element = match field.base {
            Base::Primitive(p) => p.size(),
            Base::String => 4,
            Base::Time | Base::Duration => 8,
            Base::Message(i) => self.types[i].as_ref().map_or(0, |t| t.min_ros1_size),
        };
        match field.array {
            Array::Single => element,
            Array::Fixed(n) => element.saturating_mul(n),
            Array::Variable => 4,
        }
    }
}

impl Definitions {
    /// Parses `definition`, the text of ROS 1 type `root` (`pkg/Type`).
    pub(crate) fn parse(root: &str, definition: &str) -> Result<Self, String> {
        let sections = split_sections(root, definition)?;
        let mut map = HashMap::new();
        for (name, text) in sections {
            // The first text given for a type is the one that counts.
            map.entry(name).or_insert(text);
        }
        let mut resolver = Resolver {
            sections: map,
            index: HashMap::new(),
            in_progress: HashSet::new(),
            types: Vec::new(),
            order: Vec::new(),
        };
        resolver.resolve(root, root, 0)?;
        let types = resolver
            .types
            .into_iter()
            .map(|t| t.ok_or_else(|| "a type was left unresolved".to_owned()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            types,
            order: resolver.order,
        })
    }

    fn type_text(&self, base: Base) -> String {
        match base {
            Base::Primitive(p) => p.ros2_name().to_owned(),
            Base::String => "string".to_owned(),
            Base::Time => "builtin_interfaces/Time".to_owned(),
            Base::Duration => "builtin_interfaces/Duration".to_owned(),
            Base::Message(i) => self.types[i].name.clone(),
        }
    }

    fn ros2_text(&self, ty: &MessageType) -> String {
        let mut out = String::new();
        for entry in &ty.entries {
            match entry {
                Entry::Field(i) => {
                    let field = &ty.fields[*i];
                    if field.dropped {
                        continue;
                    }
                    out.push_str(&self.type_text(field.base));
                    match field.array {
                        Array::Single => {}
                        Array::Fixed(n) => {
                            out.push('[');
                            out.push_str(&n.to_string());
                            out.push(']');
                        }
                        Array::Variable => out.push_str("[]"),
                    }
                    out.push(' ');
                    out.push_str(&field.ros2_name);
                }
                Entry::Constant {
                    primitive,
                    name,
                    value,
                } => {
                    out.push_str(primitive.map_or("string", Primitive::ros2_name));
                    out.push(' ');
                    out.push_str(name);
                    out.push('=');
                    out.push_str(value);
                }
            }
            out.push('\n');
        }
        out
    }

    /// The ROS 2 schema in rosbag2's form: the root's text, then each type
    /// it uses after a line of 80 `=` and `MSG: pkg/Type`.
    pub(crate) fn ros2_schema(&self) -> String {
        const SEPARATOR: &str =
            "================================================================================";
        let mut out = String::new();
        for (n, dependency) in self.order.iter().enumerate() {
            let (name, text) = match *dependency {
                Dependency::Message(i) => {
                    let ty = &self.types[i];
                    (ty.name.clone(), self.ros2_text(ty))
                }
                Dependency::Time => (
                    "builtin_interfaces/Time".to_owned(),
                    "int32 sec\nuint32 nanosec\n".to_owned(),
                ),
                Dependency::Duration => (
                    "builtin_interfaces/Duration".to_owned(),
                    "int32 sec\nuint32 nanosec\n".to_owned(),
                ),
            };
            if n > 0 {
                out.push_str(SEPARATOR);
                out.push_str("\nMSG: ");
                out.push_str(&name);
                out.push('\n');
            }
            out.push_str(&text);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use std::fmt::Write as _;

    use super::*;

    const SEP: &str =
        "================================================================================";

    #[test]
    fn field_names_take_ros2_form() {
        assert_eq!(ros2_field_name("D"), "d");
        assert_eq!(ros2_field_name("frame_id"), "frame_id");
        assert_eq!(ros2_field_name("camelCase"), "camel_case");
        assert_eq!(ros2_field_name("HTTPServer"), "http_server");
        assert_eq!(ros2_field_name("x2Y"), "x2_y");
    }

    #[test]
    fn sections_resolve_header_and_package_relative_names() {
        let text = format!(
            "Header header\nPoint p # where\nPoint[2] q\n{SEP}\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n{SEP}\nMSG: geometry_msgs/Point\nfloat64 x\n"
        );
        let defs = Definitions::parse("geometry_msgs/Thing", &text).unwrap();
        let names: Vec<&str> = defs.types.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "geometry_msgs/Thing",
                "std_msgs/Header",
                "geometry_msgs/Point"
            ]
        );
        assert!(defs.types[1].fields[0].dropped);
        // seq 4 + time 8 + string 4, then one point and two more.
        assert_eq!(defs.types[0].min_ros1_size, 16 + 8 + 16);
        let schema = defs.ros2_schema();
        assert_eq!(
            schema,
            format!(
                "std_msgs/Header header\ngeometry_msgs/Point p\ngeometry_msgs/Point[2] q\n\
                 {SEP}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
                 {SEP}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n\
                 {SEP}\nMSG: geometry_msgs/Point\nfloat64 x\n"
            )
        );
    }

    #[test]
    fn constants_keep_their_text_and_carry_no_data() {
        let text = "uint8 DEBUG=1 # a comment\nstring NAME=a # not a comment\nint32 MIN = -3\nchar c\nbyte b\n";
        let defs = Definitions::parse("p/C", text).unwrap();
        assert_eq!(defs.types[0].fields.len(), 2);
        assert_eq!(
            defs.ros2_schema(),
            "uint8 DEBUG=1\nstring NAME=a # not a comment\nint32 MIN=-3\nuint8 c\nint8 b\n"
        );
    }

    #[test]
    fn bad_definitions_are_errors() {
        for (root, text) in [
            ("p/A", "q/Missing m\n"),
            ("p/A", "A self\n"),
            (
                "p/A",
                "B b\n================================================================================\nMSG: p/B\nA back\n",
            ),
            ("p/A", "int32[0] none\n"),
            ("p/A", "int32[x] bad\n"),
            ("p/A", "int32\n"),
            ("p/A", "int32 two words\n"),
            ("p/A", "Point[3 p\n"),
            ("p/A", "p/B/C/D x\n"),
            (
                "p/A",
                "int32 x\n================================================================================\n",
            ),
            ("p/A", "uint8[] X=3\n"),
            ("p/A", "geometry_msgs/Point P=3\n"),
        ] {
            assert!(
                Definitions::parse(root, text).is_err(),
                "{text:?} was accepted"
            );
        }
        assert!(normalise_type_name("not a type").is_err());
        assert!(normalise_type_name("a/b/c").is_err());
        assert_eq!(normalise_type_name("a/msg/B").unwrap(), "a/B");
    }

    #[test]
    fn deep_nesting_is_refused() {
        let mut text = String::from("T1 next\n");
        for i in 1..40 {
            write!(text, "{SEP}\nMSG: p/T{i}\nT{} next\n", i + 1).unwrap();
        }
        write!(text, "{SEP}\nMSG: p/T40\nint32 x\n").unwrap();
        let err = Definitions::parse("p/T0", &text).unwrap_err();
        assert!(err.contains("deeper"), "{err}");
    }
}
