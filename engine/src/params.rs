//! Parameters: declared schemas, keyframed values, and their validation.
//!
//! Every float or 3-vector parameter may be a constant or keyframes
//! `{keys: [[t, value], ...], interp: linear | smooth}` evaluated at the
//! simulation time of each step (unless its spec says `constant()`).

use std::collections::BTreeMap;
use std::fmt;

use glam::DVec3;
use serde::{Deserialize, Serialize};
use serde_yaml::Value;

use crate::spec::{Seg, YamlPath, did_you_mean, esc, fmt_num};

/// The type of a parameter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ParamType {
    /// A real number (may be keyframed).
    Float,
    /// An integer.
    Int,
    /// `true` or `false`.
    Bool,
    /// Free text (a file path, a label).
    Str,
    /// One of the listed words.
    Enum {
        /// The allowed words.
        choices: Vec<String>,
    },
    /// Three real numbers `[x, y, z]` (may be keyframed).
    Vec3,
    /// A list whose items all have one type.
    List {
        /// The type of each item.
        item: Box<ParamType>,
    },
    /// A mapping with declared fields.
    Struct {
        /// The fields.
        fields: Vec<ParamSpec>,
    },
}

impl ParamType {
    fn describe(&self) -> String {
        match self {
            ParamType::Float => "a number".into(),
            ParamType::Int => "an integer".into(),
            ParamType::Bool => "true or false".into(),
            ParamType::Str => "a string".into(),
            ParamType::Enum { choices } => format!("one of {}", choices.join(", ")),
            ParamType::Vec3 => "a 3-vector [x, y, z]".into(),
            ParamType::List { .. } => "a list".into(),
            ParamType::Struct { .. } => "a mapping".into(),
        }
    }
}

/// Declaration of one parameter: name, type, unit, default, range and doc.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamSpec {
    /// Name as written in YAML.
    pub name: String,
    /// Type.
    #[serde(rename = "type")]
    pub ty: ParamType,
    /// SI unit (`m`, `kg/m³`, `A·m²`; empty for dimensionless).
    pub unit: String,
    /// Default value; `None` with `required == false` means "absent unless given".
    pub default: Option<Value>,
    /// The parameter must be given.
    pub required: bool,
    /// Smallest allowed value (floats, ints, and each vector component is not checked).
    pub min: Option<f64>,
    /// Whether `min` itself is excluded.
    pub min_exclusive: bool,
    /// Largest allowed value.
    pub max: Option<f64>,
    /// Keyframes are refused (the value is read once, when the node is built).
    pub constant: bool,
    /// One-line description.
    pub doc: String,
}

impl ParamSpec {
    fn new(
        name: impl Into<String>,
        ty: ParamType,
        unit: &str,
        default: Option<Value>,
        doc: &str,
    ) -> Self {
        ParamSpec {
            name: name.into(),
            ty,
            unit: unit.into(),
            default,
            required: false,
            min: None,
            min_exclusive: false,
            max: None,
            constant: false,
            doc: doc.into(),
        }
    }
    /// A float parameter with a default.
    pub fn float(name: &str, unit: &str, default: f64, doc: &str) -> Self {
        Self::new(
            name,
            ParamType::Float,
            unit,
            Some(Value::from(default)),
            doc,
        )
    }
    /// An integer parameter with a default.
    pub fn int(name: &str, unit: &str, default: i64, doc: &str) -> Self {
        Self::new(name, ParamType::Int, unit, Some(Value::from(default)), doc)
    }
    /// A boolean parameter with a default.
    pub fn bool(name: &str, default: bool, doc: &str) -> Self {
        Self::new(name, ParamType::Bool, "", Some(Value::from(default)), doc)
    }
    /// A string parameter with a default.
    pub fn string(name: &str, default: &str, doc: &str) -> Self {
        Self::new(name, ParamType::Str, "", Some(Value::from(default)), doc)
    }
    /// A 3-vector parameter with a default.
    pub fn vec3(name: &str, unit: &str, default: [f64; 3], doc: &str) -> Self {
        let v = Value::Sequence(default.iter().map(|&x| Value::from(x)).collect());
        Self::new(name, ParamType::Vec3, unit, Some(v), doc)
    }
    /// An enumeration with a default choice.
    pub fn choice(name: &str, choices: &[&str], default: &str, doc: &str) -> Self {
        let choices = choices.iter().map(|s| s.to_string()).collect();
        Self::new(
            name,
            ParamType::Enum { choices },
            "",
            Some(Value::from(default)),
            doc,
        )
    }
    /// A list of items of one type; defaults to the empty list.
    pub fn list(name: &str, item: ParamType, doc: &str) -> Self {
        Self::new(
            name,
            ParamType::List {
                item: Box::new(item),
            },
            "",
            Some(Value::Sequence(vec![])),
            doc,
        )
    }
    /// A mapping with declared fields; defaults to all field defaults.
    pub fn structure(name: &str, fields: Vec<ParamSpec>, doc: &str) -> Self {
        Self::new(
            name,
            ParamType::Struct { fields },
            "",
            Some(Value::Mapping(Default::default())),
            doc,
        )
    }
    /// Any parameter with a custom type and default.
    pub fn custom(
        name: &str,
        ty: ParamType,
        unit: &str,
        default: Option<Value>,
        doc: &str,
    ) -> Self {
        Self::new(name, ty, unit, default, doc)
    }
    /// Makes the parameter required (no default).
    pub fn required(mut self) -> Self {
        self.required = true;
        self.default = None;
        self
    }
    /// Makes the parameter optional with no default: absent unless given.
    pub fn optional(mut self) -> Self {
        self.required = false;
        self.default = None;
        self
    }
    /// Requires `value >= min`.
    pub fn min(mut self, min: f64) -> Self {
        self.min = Some(min);
        self.min_exclusive = false;
        self
    }
    /// Requires `value > min`.
    pub fn positive(mut self) -> Self {
        self.min = Some(0.0);
        self.min_exclusive = true;
        self
    }
    /// Requires `value > min`.
    pub fn greater_than(mut self, min: f64) -> Self {
        self.min = Some(min);
        self.min_exclusive = true;
        self
    }
    /// Requires `value <= max`.
    pub fn max(mut self, max: f64) -> Self {
        self.max = Some(max);
        self
    }
    /// Refuses keyframes.
    pub fn constant(mut self) -> Self {
        self.constant = true;
        self
    }

    fn check_range(&self, x: f64) -> Result<(), String> {
        self.check_length(x)?;
        if let Some(min) = self.min
            && ((self.min_exclusive && x <= min) || (!self.min_exclusive && x < min))
        {
            let op = if self.min_exclusive { ">" } else { ">=" };
            return Err(format!(
                "parameter `{}` must be {op} {}, got {}",
                self.name,
                fmt_num(min),
                fmt_num(x)
            ));
        }
        if let Some(max) = self.max
            && x > max
        {
            return Err(format!(
                "parameter `{}` must be <= {}, got {}",
                self.name,
                fmt_num(max),
                fmt_num(x)
            ));
        }
        Ok(())
    }
}

/// Largest length, m, a parameter in metres may hold: far beyond any
/// simulated vessel, and small enough that positions stay finite in `f32`
/// and lattice sizes computed from them stay meaningful.
pub const MAX_LENGTH: f64 = 1.0e6;

impl ParamSpec {
    fn check_length(&self, x: f64) -> Result<(), String> {
        if self.unit == "m" && x.abs() > MAX_LENGTH {
            return Err(format!(
                "parameter `{}` is {} m, beyond {} m (1000 km): lengths are in metres",
                self.name,
                fmt_num(x),
                fmt_num(MAX_LENGTH)
            ));
        }
        Ok(())
    }

    fn check_vec3(&self, v: DVec3) -> Result<(), String> {
        if self.unit == "m" && v.abs().max_element() > MAX_LENGTH {
            return Err(format!(
                "parameter `{}` is {} m, beyond {} m (1000 km) on an axis: positions are in metres",
                self.name,
                crate::spec::fmt_vec3(v.to_array()),
                fmt_num(MAX_LENGTH)
            ));
        }
        Ok(())
    }
}

/// How keyframes are interpolated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Interp {
    /// Straight lines between keys.
    Linear,
    /// Smoothstep between keys: zero rate of change at every key.
    Smooth,
}

/// Values that keyframes interpolate.
pub trait Lerp: Copy {
    /// `a + (b - a) s`.
    fn lerp(a: Self, b: Self, s: f64) -> Self;
}
impl Lerp for f64 {
    fn lerp(a: Self, b: Self, s: f64) -> Self {
        a + (b - a) * s
    }
}
impl Lerp for DVec3 {
    fn lerp(a: Self, b: Self, s: f64) -> Self {
        a + (b - a) * s
    }
}

/// A value that may change over simulation time.
#[derive(Clone, Debug, PartialEq)]
pub enum Signal<T> {
    /// The same value at every time.
    Const(T),
    /// Keys `(t, value)` in increasing `t`; held constant before the first
    /// and after the last key.
    Keys(Vec<(f64, T)>, Interp),
}

impl<T: Lerp> Signal<T> {
    /// The value at simulation time `t` (seconds).
    pub fn at(&self, t: f64) -> T {
        match self {
            Signal::Const(v) => *v,
            Signal::Keys(keys, interp) => {
                let i = keys.partition_point(|(kt, _)| *kt <= t);
                if i == 0 {
                    return keys[0].1;
                }
                if i == keys.len() {
                    return keys[i - 1].1;
                }
                let (t0, a) = keys[i - 1];
                let (t1, b) = keys[i];
                let mut s = (t - t0) / (t1 - t0);
                if *interp == Interp::Smooth {
                    s = s * s * (3.0 - 2.0 * s);
                }
                T::lerp(a, b, s)
            }
        }
    }

    /// True when the value never changes.
    pub fn is_const(&self) -> bool {
        matches!(self, Signal::Const(_))
    }
}

/// A validated parameter value.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    /// See [`ParamType::Float`].
    Float(Signal<f64>),
    /// See [`ParamType::Int`].
    Int(i64),
    /// See [`ParamType::Bool`].
    Bool(bool),
    /// See [`ParamType::Str`] and [`ParamType::Enum`].
    Str(String),
    /// See [`ParamType::Vec3`].
    Vec3(Signal<DVec3>),
    /// See [`ParamType::List`].
    List(Vec<ParamValue>),
    /// See [`ParamType::Struct`].
    Struct(ParamSet),
}

impl ParamValue {
    /// The float at time `t`, if this is a float.
    pub fn as_f64_at(&self, t: f64) -> Option<f64> {
        match self {
            ParamValue::Float(s) => Some(s.at(t)),
            ParamValue::Int(i) => Some(*i as f64),
            _ => None,
        }
    }
    /// The vector at time `t`, if this is a vector.
    pub fn as_vec3_at(&self, t: f64) -> Option<DVec3> {
        match self {
            ParamValue::Vec3(s) => Some(s.at(t)),
            _ => None,
        }
    }
    /// The set of fields, if this is a struct.
    pub fn as_struct(&self) -> Option<&ParamSet> {
        match self {
            ParamValue::Struct(s) => Some(s),
            _ => None,
        }
    }
}

/// The validated parameters of one node (or one struct-typed parameter):
/// every declared parameter with a value or default is present.
///
/// Accessors panic when asked for a name the node did not declare with that
/// type: that is a bug in the node, not bad input (input was validated).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParamSet {
    values: BTreeMap<String, ParamValue>,
}

impl ParamSet {
    /// The value of `name`, if present.
    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.get(name)
    }
    /// True when `name` has a value (given or defaulted).
    pub fn has(&self, name: &str) -> bool {
        self.values.contains_key(name)
    }
    fn expect(&self, name: &str) -> &ParamValue {
        self.values
            .get(name)
            .unwrap_or_else(|| panic!("node asked for undeclared or absent parameter `{name}`"))
    }
    /// Float `name` at time 0 (for constant parameters).
    pub fn f64(&self, name: &str) -> f64 {
        self.f64_at(name, 0.0)
    }
    /// Float `name` at simulation time `t`.
    pub fn f64_at(&self, name: &str, t: f64) -> f64 {
        self.expect(name)
            .as_f64_at(t)
            .unwrap_or_else(|| panic!("parameter `{name}` is not a float"))
    }
    /// The float signal `name` (to evaluate later).
    pub fn signal(&self, name: &str) -> Signal<f64> {
        match self.expect(name) {
            ParamValue::Float(s) => s.clone(),
            ParamValue::Int(i) => Signal::Const(*i as f64),
            _ => panic!("parameter `{name}` is not a float"),
        }
    }
    /// Vector `name` at time 0.
    pub fn vec3(&self, name: &str) -> DVec3 {
        self.vec3_at(name, 0.0)
    }
    /// Vector `name` at simulation time `t`.
    pub fn vec3_at(&self, name: &str, t: f64) -> DVec3 {
        self.expect(name)
            .as_vec3_at(t)
            .unwrap_or_else(|| panic!("parameter `{name}` is not a vector"))
    }
    /// The vector signal `name`.
    pub fn vec3_signal(&self, name: &str) -> Signal<DVec3> {
        match self.expect(name) {
            ParamValue::Vec3(s) => s.clone(),
            _ => panic!("parameter `{name}` is not a vector"),
        }
    }
    /// Integer `name`.
    pub fn int(&self, name: &str) -> i64 {
        match self.expect(name) {
            ParamValue::Int(i) => *i,
            _ => panic!("parameter `{name}` is not an integer"),
        }
    }
    /// Boolean `name`.
    pub fn bool(&self, name: &str) -> bool {
        match self.expect(name) {
            ParamValue::Bool(b) => *b,
            _ => panic!("parameter `{name}` is not a boolean"),
        }
    }
    /// String or enum `name`.
    pub fn str(&self, name: &str) -> &str {
        match self.expect(name) {
            ParamValue::Str(s) => s,
            _ => panic!("parameter `{name}` is not a string"),
        }
    }
    /// List `name`.
    pub fn list(&self, name: &str) -> &[ParamValue] {
        match self.expect(name) {
            ParamValue::List(l) => l,
            _ => panic!("parameter `{name}` is not a list"),
        }
    }
    /// Struct `name`.
    pub fn structure(&self, name: &str) -> &ParamSet {
        match self.expect(name) {
            ParamValue::Struct(s) => s,
            _ => panic!("parameter `{name}` is not a struct"),
        }
    }
    /// Names present, in order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.values.keys().map(|s| s.as_str())
    }
}

/// A problem with one parameter value, at `path` below the node's `params`.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamError {
    /// Where, relative to the node's `params` mapping.
    pub path: YamlPath,
    /// What is wrong, naming what the user wrote.
    pub message: String,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

/// Validates `given` (the YAML `params` mapping, or null) against `specs`,
/// collecting every error.
pub fn validate_params(specs: &[ParamSpec], given: &Value) -> Result<ParamSet, Vec<ParamError>> {
    let mut errors = Vec::new();
    let set = validate_struct(specs, given, &YamlPath::default(), &mut errors);
    if errors.is_empty() {
        Ok(set)
    } else {
        Err(errors)
    }
}

fn err(errors: &mut Vec<ParamError>, path: &YamlPath, message: String) {
    errors.push(ParamError {
        path: path.clone(),
        message,
    });
}

fn validate_struct(
    specs: &[ParamSpec],
    given: &Value,
    path: &YamlPath,
    errors: &mut Vec<ParamError>,
) -> ParamSet {
    let empty = serde_yaml::Mapping::new();
    let map = match given {
        Value::Null => &empty,
        Value::Mapping(m) => m,
        other => {
            err(
                errors,
                path,
                format!("expected a mapping of parameters, found {}", kind_of(other)),
            );
            return ParamSet::default();
        }
    };
    let mut set = ParamSet::default();
    for (k, v) in map {
        let Some(key) = k.as_str() else {
            err(
                errors,
                path,
                format!("parameter names must be strings, found {}", kind_of(k)),
            );
            continue;
        };
        let p = path.child(Seg::Key(key.to_string()));
        match specs.iter().find(|s| s.name == key) {
            None => {
                let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
                let hint = did_you_mean(key, &names);
                let key = esc(key);
                let msg = if names.is_empty() {
                    format!("unknown parameter `{key}`: this node takes no parameters")
                } else {
                    format!(
                        "unknown parameter `{key}`{hint}; expected one of: {}",
                        names.join(", ")
                    )
                };
                err(errors, &p, msg);
            }
            Some(spec) => {
                if let Some(value) = validate_value(spec, &spec.ty, v, &p, errors) {
                    set.values.insert(key.to_string(), value);
                }
            }
        }
    }
    for spec in specs {
        if set.values.contains_key(&spec.name) || map.contains_key(Value::from(spec.name.as_str()))
        {
            continue;
        }
        if spec.required {
            err(
                errors,
                path,
                format!("missing required parameter `{}` ({})", spec.name, spec.doc),
            );
        } else if let Some(d) = &spec.default {
            let mut sub = Vec::new();
            if let Some(value) = validate_value(spec, &spec.ty, d, path, &mut sub) {
                set.values.insert(spec.name.clone(), value);
            }
            // A default that fails its own spec is a bug in the node declaration.
            debug_assert!(
                sub.is_empty(),
                "default of `{}` is invalid: {:?}",
                spec.name,
                sub
            );
        }
    }
    set
}

fn kind_of(v: &Value) -> &'static str {
    match v {
        Value::Null => "nothing (null)",
        Value::Bool(_) => "a boolean",
        Value::Number(n) if n.is_f64() => "a number",
        Value::Number(_) => "an integer",
        Value::String(_) => "a string",
        Value::Sequence(_) => "a list",
        Value::Mapping(_) => "a mapping",
        Value::Tagged(_) => "a tagged value",
    }
}

/// What `v` is, with its value when it is short (`a string "1e400"`).
fn found(v: &Value) -> String {
    match v {
        Value::String(s) if s.chars().count() <= 40 => format!("a string {s:?}"),
        Value::Number(n) => format!("{} {}", kind_of(v), n),
        Value::Bool(b) => format!("{b}"),
        Value::Mapping(m) => {
            let keys: Vec<String> = m
                .keys()
                .take(4)
                .map(|k| match k.as_str() {
                    Some(k) => format!("`{}`", esc(k)),
                    None => "?".into(),
                })
                .collect();
            format!("a mapping with keys {}", keys.join(", "))
        }
        _ => kind_of(v).to_string(),
    }
}

/// A 3-vector's components that are not finite numbers, as an error.
fn bad_vec3(name: &str, v: &Value) -> Option<String> {
    let s = v.as_sequence().filter(|s| s.len() == 3)?;
    s.iter().enumerate().find_map(|(i, c)| match c.as_f64() {
        Some(x) if x.is_finite() => None,
        _ => Some(format!(
            "parameter `{name}`: component {i} of [x, y, z] must be a finite number, found {}",
            found(c)
        )),
    })
}

fn is_keyframes(v: &Value) -> bool {
    v.as_mapping().is_some_and(|m| m.contains_key("keys"))
}

fn validate_value(
    spec: &ParamSpec,
    ty: &ParamType,
    v: &Value,
    path: &YamlPath,
    errors: &mut Vec<ParamError>,
) -> Option<ParamValue> {
    let name = &spec.name;
    let mismatch = |errors: &mut Vec<ParamError>| {
        err(
            errors,
            path,
            format!(
                "parameter `{name}` expects {}, found {}",
                ty.describe(),
                found(v)
            ),
        );
        None
    };
    match ty {
        ParamType::Float | ParamType::Vec3 if is_keyframes(v) => {
            if spec.constant {
                err(
                    errors,
                    path,
                    format!(
                        "parameter `{name}` cannot be keyframed: it is read once when the node is built"
                    ),
                );
                return None;
            }
            validate_keyframes(spec, ty, v, path, errors)
        }
        ParamType::Float | ParamType::Vec3 if v.is_mapping() => {
            err(
                errors,
                path,
                format!(
                    "parameter `{name}` expects {} or keyframes {{keys: [[t, value], ...], interp: linear | smooth}}, found {}{}",
                    ty.describe(),
                    found(v),
                    misspelled_keys(v)
                ),
            );
            None
        }
        ParamType::Float => match v.as_f64() {
            Some(x) if x.is_finite() => match spec.check_range(x) {
                Ok(()) => Some(ParamValue::Float(Signal::Const(x))),
                Err(m) => {
                    err(errors, path, m);
                    None
                }
            },
            Some(x) => {
                err(
                    errors,
                    path,
                    format!("parameter `{name}` must be finite, got {x}"),
                );
                None
            }
            None => mismatch(errors),
        },
        ParamType::Vec3 => match as_vec3(v) {
            Some(x) => match spec.check_vec3(x) {
                Ok(()) => Some(ParamValue::Vec3(Signal::Const(x))),
                Err(m) => {
                    err(errors, path, m);
                    None
                }
            },
            None => match bad_vec3(name, v) {
                Some(m) => {
                    err(errors, path, m);
                    None
                }
                None => mismatch(errors),
            },
        },
        ParamType::Int => match v.as_i64() {
            Some(i) => match spec.check_range(i as f64) {
                Ok(()) => Some(ParamValue::Int(i)),
                Err(m) => {
                    err(errors, path, m);
                    None
                }
            },
            None => mismatch(errors),
        },
        ParamType::Bool => match v.as_bool() {
            Some(b) => Some(ParamValue::Bool(b)),
            None => mismatch(errors),
        },
        ParamType::Str => match v.as_str() {
            Some(s) => Some(ParamValue::Str(s.to_string())),
            None => mismatch(errors),
        },
        ParamType::Enum { choices } => match v.as_str() {
            Some(s) if choices.iter().any(|c| c == s) => Some(ParamValue::Str(s.to_string())),
            Some(s) => {
                let names: Vec<&str> = choices.iter().map(|c| c.as_str()).collect();
                err(
                    errors,
                    path,
                    format!(
                        "parameter `{name}` must be one of {}, got `{}`{}",
                        names.join(", "),
                        esc(s),
                        did_you_mean(s, &names)
                    ),
                );
                None
            }
            None => mismatch(errors),
        },
        ParamType::List { item } => match v {
            Value::Sequence(items) => {
                let mut out = Vec::with_capacity(items.len());
                for (i, it) in items.iter().enumerate() {
                    if let Some(x) =
                        validate_value(spec, item, it, &path.child(Seg::Index(i)), errors)
                    {
                        out.push(x);
                    }
                }
                Some(ParamValue::List(out))
            }
            _ => mismatch(errors),
        },
        ParamType::Struct { fields } => match v {
            Value::Mapping(_) | Value::Null => {
                Some(ParamValue::Struct(validate_struct(fields, v, path, errors)))
            }
            _ => mismatch(errors),
        },
    }
}

/// ` (did you mean `keys`?)` when a key of the mapping `v` is close to it.
fn misspelled_keys(v: &Value) -> String {
    v.as_mapping()
        .into_iter()
        .flat_map(|m| m.keys())
        .filter_map(|k| k.as_str())
        .map(|k| did_you_mean(k, &["keys"]))
        .find(|h| !h.is_empty())
        .unwrap_or_default()
}

fn as_vec3(v: &Value) -> Option<DVec3> {
    let s = v.as_sequence()?;
    if s.len() != 3 {
        return None;
    }
    let x: Vec<f64> = s
        .iter()
        .filter_map(|c| c.as_f64())
        .filter(|c| c.is_finite())
        .collect();
    (x.len() == 3).then(|| DVec3::new(x[0], x[1], x[2]))
}

fn validate_keyframes(
    spec: &ParamSpec,
    ty: &ParamType,
    v: &Value,
    path: &YamlPath,
    errors: &mut Vec<ParamError>,
) -> Option<ParamValue> {
    let name = &spec.name;
    let map = v.as_mapping()?;
    let mut ok = true;
    let mut interp = Interp::Linear;
    for (k, val) in map {
        match k.as_str() {
            Some("keys") => {}
            Some("interp") => match val.as_str() {
                Some("linear") => interp = Interp::Linear,
                Some("smooth") => interp = Interp::Smooth,
                _ => {
                    let got = match val.as_str() {
                        Some(s) => format!("`{}`", esc(s)),
                        None => found(val),
                    };
                    let hint = val
                        .as_str()
                        .map(|s| did_you_mean(s, &["linear", "smooth"]))
                        .unwrap_or_default();
                    err(
                        errors,
                        &path.child(Seg::Key("interp".into())),
                        format!(
                            "keyframes of `{name}`: `interp` must be linear or smooth, got {got}{hint}"
                        ),
                    );
                    ok = false;
                }
            },
            other => {
                let key = other.unwrap_or("?");
                err(
                    errors,
                    &path.child(Seg::Key(key.into())),
                    format!(
                        "keyframes of `{name}`: unknown key `{}`{}; expected keys, interp",
                        esc(key),
                        did_you_mean(key, &["keys", "interp"])
                    ),
                );
                ok = false;
            }
        }
    }
    let kpath = path.child(Seg::Key("keys".into()));
    let Some(keys) = map.get("keys").and_then(|k| k.as_sequence()) else {
        err(
            errors,
            &kpath,
            format!("keyframes of `{name}`: `keys` must be a list of [time, value] pairs"),
        );
        return None;
    };
    if keys.is_empty() {
        err(
            errors,
            &kpath,
            format!("keyframes of `{name}`: `keys` must hold at least one [time, value] pair"),
        );
        return None;
    }
    let mut f = Vec::new();
    let mut vecs = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (i, key) in keys.iter().enumerate() {
        let p = kpath.child(Seg::Index(i));
        let pair = key.as_sequence().filter(|s| s.len() == 2);
        let Some(pair) = pair else {
            err(
                errors,
                &p,
                format!("keyframes of `{name}`: key {i} must be a pair [time, value]"),
            );
            ok = false;
            continue;
        };
        let Some(t) = pair[0].as_f64().filter(|t| t.is_finite()) else {
            err(
                errors,
                &p,
                format!("keyframes of `{name}`: key {i} has a time that is not a number"),
            );
            ok = false;
            continue;
        };
        if t <= last_t {
            err(
                errors,
                &p,
                format!(
                    "keyframes of `{name}`: key times must increase, but key {i} at t = {t} s does not come after t = {last_t} s"
                ),
            );
            ok = false;
        }
        last_t = t;
        match ty {
            ParamType::Float => match pair[1].as_f64().filter(|x| x.is_finite()) {
                Some(x) => match spec.check_range(x) {
                    Ok(()) => f.push((t, x)),
                    Err(m) => {
                        err(errors, &p, format!("{m} (key {i})"));
                        ok = false;
                    }
                },
                None => {
                    err(
                        errors,
                        &p,
                        format!(
                            "keyframes of `{name}`: key {i} expects a number, found {}",
                            kind_of(&pair[1])
                        ),
                    );
                    ok = false;
                }
            },
            _ => match as_vec3(&pair[1]) {
                Some(x) => match spec.check_vec3(x) {
                    Ok(()) => vecs.push((t, x)),
                    Err(m) => {
                        err(errors, &p, format!("{m} (key {i})"));
                        ok = false;
                    }
                },
                None => {
                    err(
                        errors,
                        &p,
                        format!(
                            "keyframes of `{name}`: key {i} expects a 3-vector [x, y, z], found {}",
                            kind_of(&pair[1])
                        ),
                    );
                    ok = false;
                }
            },
        }
    }
    if !ok {
        return None;
    }
    Some(match ty {
        ParamType::Float => ParamValue::Float(Signal::Keys(f, interp)),
        _ => ParamValue::Vec3(Signal::Keys(vecs, interp)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn yaml(s: &str) -> Value {
        serde_yaml::from_str(s).unwrap()
    }

    #[test]
    fn keyframes_interpolate_linearly_and_hold_at_ends() {
        let specs = [ParamSpec::float("a", "m", 0.0, "")];
        let set = validate_params(&specs, &yaml("a: {keys: [[0, 0], [2, 4]]}")).unwrap();
        assert_eq!(set.f64_at("a", -1.0), 0.0);
        assert_eq!(set.f64_at("a", 1.0), 2.0);
        assert_eq!(set.f64_at("a", 3.0), 4.0);
    }

    #[test]
    fn smooth_keyframes_ease_at_the_keys() {
        let specs = [ParamSpec::vec3("p", "m", [0.0; 3], "")];
        let set = validate_params(
            &specs,
            &yaml("p: {keys: [[0, [0,0,0]], [1, [0,0,1]]], interp: smooth}"),
        )
        .unwrap();
        assert!((set.vec3_at("p", 0.5).z - 0.5).abs() < 1e-12);
        assert!((set.vec3_at("p", 0.1).z - 0.028).abs() < 1e-12);
    }

    #[test]
    fn range_violation_names_parameter_and_value() {
        let specs = [ParamSpec::float("dt", "s", 1e-3, "").positive()];
        let e = validate_params(&specs, &yaml("dt: -1")).unwrap_err();
        assert_eq!(e[0].message, "parameter `dt` must be > 0, got -1");
    }

    #[test]
    fn defaults_fill_missing_parameters() {
        let specs = [
            ParamSpec::float("a", "m", 1.5, ""),
            ParamSpec::string("s", "x", ""),
        ];
        let set = validate_params(&specs, &Value::Null).unwrap();
        assert_eq!(set.f64("a"), 1.5);
        assert_eq!(set.str("s"), "x");
    }

    #[test]
    fn unknown_parameter_suggests_close_name() {
        let specs = [ParamSpec::float("spacing", "m", 0.1, "")];
        let e = validate_params(&specs, &yaml("spacin: 1")).unwrap_err();
        assert!(
            e[0].message.contains("did you mean `spacing`"),
            "{}",
            e[0].message
        );
    }

    #[test]
    fn constant_parameter_refuses_keyframes() {
        let specs = [ParamSpec::float("a", "m", 0.0, "").constant()];
        let e = validate_params(&specs, &yaml("a: {keys: [[0, 1]]}")).unwrap_err();
        assert!(e[0].message.contains("cannot be keyframed"));
    }
}
