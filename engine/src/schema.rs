//! JSON Schema of the graph format, generated from the registered node
//! types so editors can complete node types, ports and parameters.
//! Inline throughout (no `$ref`), for tools that do not resolve references.

use serde_json::{Value, json};

use crate::node::Registry;
use crate::params::{ParamSpec, ParamType};

fn keyframes(value: Value) -> Value {
    json!({
        "type": "object",
        "description": "keyframes: [[time in s, value], ...], held before the first and after the last key",
        "properties": {
            "keys": {"type": "array", "minItems": 1, "items": {"type": "array", "prefixItems": [{"type": "number"}, value], "minItems": 2, "maxItems": 2}},
            "interp": {"enum": ["linear", "smooth"]}
        },
        "required": ["keys"],
        "additionalProperties": false
    })
}

fn type_schema(spec: &ParamSpec, ty: &ParamType) -> Value {
    let number = || {
        let mut n = json!({"type": "number"});
        if let Some(min) = spec.min {
            n[if spec.min_exclusive {
                "exclusiveMinimum"
            } else {
                "minimum"
            }] = json!(min);
        }
        if let Some(max) = spec.max {
            n["maximum"] = json!(max);
        }
        n
    };
    let vec3 =
        || json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3});
    match ty {
        ParamType::Float if spec.constant => number(),
        ParamType::Float => json!({"anyOf": [number(), keyframes(number())]}),
        ParamType::Vec3 if spec.constant => vec3(),
        ParamType::Vec3 => json!({"anyOf": [vec3(), keyframes(vec3())]}),
        ParamType::Int => json!({"type": "integer"}),
        ParamType::Bool => json!({"type": "boolean"}),
        ParamType::Str => json!({"type": "string"}),
        ParamType::Enum { choices } => json!({"enum": choices}),
        ParamType::List { item } => json!({"type": "array", "items": type_schema(spec, item)}),
        ParamType::Struct { fields } => params_schema(fields),
    }
}

fn params_schema(specs: &[ParamSpec]) -> Value {
    let mut props = serde_json::Map::new();
    for p in specs {
        let mut s = type_schema(p, &p.ty);
        let unit = if p.unit.is_empty() {
            String::new()
        } else {
            format!(" [{}]", p.unit)
        };
        s["description"] = json!(format!("{}{unit}", p.doc));
        if let Some(d) = &p.default {
            s["default"] = serde_json::to_value(d).unwrap_or(Value::Bool(false));
        }
        props.insert(p.name.clone(), s);
    }
    let required: Vec<&str> = specs
        .iter()
        .filter(|p| p.required)
        .map(|p| p.name.as_str())
        .collect();
    json!({"type": "object", "properties": props, "required": required, "additionalProperties": false})
}

/// The schema of a graph file using the node types of `registry`.
pub fn graph_schema(registry: &Registry) -> Value {
    let input_ref = json!({"type": "string", "pattern": "^[A-Za-z0-9_-]+/[A-Za-z0-9_-]+(@prev)?$",
        "description": "node/port, or node/port@prev for last step's value"});
    let variants: Vec<Value> = registry
        .infos()
        .iter()
        .map(|info| {
            let mut inputs = serde_json::Map::new();
            for p in &info.inputs {
                let s = if p.multi {
                    json!({"anyOf": [input_ref, {"type": "array", "items": input_ref}], "description": format!("{} ({})", p.doc, p.ty)})
                } else {
                    let mut s = input_ref.clone();
                    s["description"] = json!(format!("{} ({})", p.doc, p.ty));
                    s
                };
                inputs.insert(p.name.clone(), s);
            }
            json!({
                "if": {"properties": {"type": {"const": info.name}}},
                "then": {"properties": {
                    "params": params_schema(&info.params),
                    "inputs": {"type": "object", "properties": inputs, "additionalProperties": false}
                }}
            })
        })
        .collect();
    let names: Vec<&str> = registry.names();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "ferroflow graph",
        "type": "object",
        "required": ["clock", "nodes"],
        "additionalProperties": false,
        "properties": {
            "clock": {
                "type": "object",
                "additionalProperties": false,
                "required": ["dt"],
                "properties": {
                    "dt": {"type": "number", "exclusiveMinimum": 0, "description": "step [s]"},
                    "steps": {"type": "integer", "minimum": 0, "description": "number of steps"},
                    "duration": {"type": "number", "minimum": 0, "description": "simulated time [s]"},
                    "seed": {"type": "integer", "minimum": 0, "description": "seed of every random choice"}
                }
            },
            "plugins": {"type": "array", "items": {"type": "string"}, "description": "shared libraries with node types"},
            "nodes": {
                "type": "array",
                "minItems": 1,
                "items": {
                    "type": "object",
                    "required": ["id", "type"],
                    "additionalProperties": false,
                    "properties": {
                        "id": {"type": "string", "pattern": "^[A-Za-z0-9_-]+$"},
                        "type": {"enum": names},
                        "params": {"type": "object"},
                        "inputs": {"type": "object"},
                        "every": {"anyOf": [{"type": "integer", "minimum": 1}, {"type": "string", "pattern": "^[0-9./ ]+m?s$"}],
                                   "description": "every N steps, or a period such as 1/30s"},
                        "record": {"anyOf": [{"type": "boolean"}, {"type": "object", "properties": {"exclude": {"type": "array", "items": {"type": "string"}}, "every": {"anyOf": [{"type": "integer", "minimum": 1}, {"type": "string"}]}}, "additionalProperties": false}]}
                    },
                    "allOf": variants
                }
            }
        }
    })
}
