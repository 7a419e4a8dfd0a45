//! Randomized round trips: graphs with random structure, every dtype, random float bit
//! patterns (NaN payloads, subnormals, negative zero), odd strings and nested attributes must
//! survive `parse(print(g))` and JSON exactly.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_ir::{
    AttrValue, DType, Dim, Form, Graph, Node, Op, Outlet, Tensor, TensorData, TensorType, Unsupported, parse, print,
};

const ODD_STRINGS: &[&str] =
    &["plain", "with space", "quote\"inside", "back\\slash", "new\nline", "tab\t", "ünïcödé ✓", ""];

fn random_tensor(rng: &mut ChaCha8Rng) -> Tensor {
    let rank = rng.random_range(0..3);
    let shape: Vec<usize> = (0..rank).map(|_| rng.random_range(0..4)).collect();
    let n: usize = shape.iter().product();
    let data = match rng.random_range(0..8) {
        0 => TensorData::F32((0..n).map(|_| f32::from_bits(rng.random())).collect()),
        1 => TensorData::F64((0..n).map(|_| f64::from_bits(rng.random())).collect()),
        2 => TensorData::I8((0..n).map(|_| rng.random()).collect()),
        3 => TensorData::I16((0..n).map(|_| rng.random()).collect()),
        4 => TensorData::I32((0..n).map(|_| rng.random()).collect()),
        5 => TensorData::I64((0..n).map(|_| rng.random()).collect()),
        6 => TensorData::U8((0..n).map(|_| rng.random()).collect()),
        _ => TensorData::Bool((0..n).map(|_| rng.random()).collect()),
    };
    Tensor::new(shape, data).expect("sizes agree")
}

fn random_value(rng: &mut ChaCha8Rng, depth: u32) -> AttrValue {
    match rng.random_range(0..if depth > 2 { 6 } else { 8 }) {
        0 => AttrValue::Int(rng.random()),
        1 => AttrValue::Float(f64::from_bits(rng.random())),
        2 => AttrValue::Bool(rng.random()),
        3 => AttrValue::Str(ODD_STRINGS[rng.random_range(0..ODD_STRINGS.len())].to_string()),
        4 => AttrValue::Ident(format!("word_{}", rng.random_range(0..100))),
        5 => AttrValue::Tensor(random_tensor(rng)),
        6 => AttrValue::List((0..rng.random_range(0..4)).map(|_| random_value(rng, depth + 1)).collect()),
        _ => AttrValue::Struct(
            format!("rec{}", rng.random_range(0..5)),
            (0..rng.random_range(0..3)).map(|i| (format!("f{i}"), random_value(rng, depth + 1))).collect(),
        ),
    }
}

fn random_type(rng: &mut ChaCha8Rng) -> TensorType {
    let dtype = DType::ALL[rng.random_range(0..DType::ALL.len())];
    let rank = rng.random_range(0..3);
    let shape = (0..rank).map(|_| if rng.random() { Dim::Sym("N".into()) } else { Dim::Fixed(rng.random_range(1..9)) });
    TensorType { dtype, shape: shape.collect() }
}

fn random_graph(seed: u64) -> Graph {
    let rng = &mut ChaCha8Rng::seed_from_u64(seed);
    let mut g = Graph::new(ODD_STRINGS[rng.random_range(0..ODD_STRINGS.len())]);
    g.metadata.insert("seed".into(), seed.to_string());
    g.metadata.insert(ODD_STRINGS[rng.random_range(0..ODD_STRINGS.len())].into(), "v".into());
    let mut values: Vec<Outlet> = Vec::new();
    for i in 0..rng.random_range(1..3) {
        values.push(g.add_input(format!("in{i}"), random_type(rng)));
    }
    for _ in 0..rng.random_range(1..12) {
        let n_operands = rng.random_range(0..3usize);
        let operands: Vec<Outlet> = (0..n_operands).map(|_| values[rng.random_range(0..values.len())]).collect();
        let n_results = rng.random_range(0..3usize);
        let op = match rng.random_range(0..3) {
            0 if n_operands == 0 => Op::Const(random_tensor(rng)),
            _ => Op::Unsupported(Unsupported {
                op_type: ODD_STRINGS[rng.random_range(0..ODD_STRINGS.len())].to_string(),
                domain: if rng.random() { String::new() } else { "ai.s2act".into() },
                attrs: (0..rng.random_range(0..4)).map(|i| (format!("a{i}"), random_value(rng, 0))).collect(),
            }),
        };
        let n_results = if matches!(op, Op::Const(_)) { 1 } else { n_results };
        let mut node = Node { op, outputs: (0..n_results).map(|_| random_type(rng)).collect(), name: None };
        if rng.random() {
            node.name = Some(ODD_STRINGS[rng.random_range(0..ODD_STRINGS.len())].to_string());
        }
        let id = g.add(node, &operands);
        values.extend((0..n_results).map(|p| Outlet::new(id, p as u16)));
        // Remove an earlier node now and then, so ids have gaps as they do after passes.
        if rng.random_range(0..5) == 0 && g.users(id).is_empty() && !g.inputs.contains(&id) {
            g.remove(id);
            values.retain(|v| v.node != id);
        }
    }
    let last = *values.last().expect("at least one input");
    let out_ty = g.outlet_type(last).cloned().unwrap();
    let out = g.add(Node::new(Op::Output { name: "out".into() }, out_ty), &[last]);
    g.outputs.push(out);
    g
}

#[test]
fn random_graphs_round_trip_through_text_and_json() {
    for seed in 0..400 {
        let g = random_graph(seed);
        let text = print(&g, Form::Full);
        let back = parse(&text).unwrap_or_else(|e| panic!("seed {seed}: {e}\n{text}"));
        assert_eq!(back, g, "seed {seed}: text round trip differs\n{text}");
        let json = serde_json::to_string(&g).unwrap();
        let back: Graph = serde_json::from_str(&json).unwrap_or_else(|e| panic!("seed {seed}: {e}\n{json}"));
        assert_eq!(back, g, "seed {seed}: JSON round trip differs");
    }
}

#[test]
fn truncated_text_never_panics() {
    let text = print(&random_graph(7), Form::Full);
    let mut cut = 0;
    while cut < text.len() {
        if text.is_char_boundary(cut) {
            // Every prefix either parses or gives an error with a position; it must not panic.
            if let Err(e) = parse(&text[..cut]) {
                assert!(e.pos.line >= 1 && e.pos.col >= 1);
            }
        }
        cut += 1;
    }
}
