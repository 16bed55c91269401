//! docs/protocol.md's frame tables against the frames hmas sends: every frame it documents
//! (`<!-- frame NAME size=S align=A -->` and the table after it) has the iceoryx2 type name,
//! size, alignment and fields, in order, at the offsets and of the sizes that the one Rust
//! definition has. A client written from the document alone then reads and writes what hmas
//! does; a change to a frame that the document does not follow fails here.

use hmas_iceoryx2::frames::{AgentState, ControlWire, StateHeaderWire};
use hmas_iceoryx2::iceoryx2::prelude::ZeroCopySend;
use hmas_runtime::msg::{Control, StateHeader};
use std::mem::{align_of, offset_of, size_of};

/// A frame as the document describes it.
#[derive(Debug, PartialEq)]
struct Frame {
    name: String,
    size: usize,
    align: usize,
    /// (field, offset, size, type), in the table's order.
    fields: Vec<(String, usize, usize, String)>,
}

/// Every frame documented in `doc`.
fn documented(doc: &str) -> Vec<Frame> {
    let mut frames = Vec::new();
    let mut lines = doc.lines().peekable();
    while let Some(line) = lines.next() {
        let Some(spec) = line.trim().strip_prefix("<!-- frame ") else {
            continue;
        };
        let mut words = spec.trim_end_matches("-->").split_whitespace();
        let name = words.next().expect("a frame's name").to_owned();
        let mut number = |key: &str| -> usize {
            let w = words.next().unwrap_or_else(|| panic!("{name}: no {key}="));
            w.strip_prefix(key)
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{name}: {w}"))
        };
        let (size, align) = (number("size="), number("align="));
        // The table: the first line that starts with `|`, its rule, then its rows.
        let rows: Vec<&str> = lines
            .by_ref()
            .skip_while(|l| !l.starts_with('|'))
            .take_while(|l| l.starts_with('|'))
            .skip(2)
            .collect();
        let fields = rows
            .iter()
            .map(|row| {
                let cells: Vec<&str> = row.split('|').map(str::trim).collect();
                let n = |s: &str| {
                    s.parse::<usize>()
                        .unwrap_or_else(|_| panic!("{name}: {row}"))
                };
                let ty = cells[4].trim_matches('`').to_owned();
                (
                    cells[3].trim_matches('`').to_owned(),
                    n(cells[1]),
                    n(cells[2]),
                    ty,
                )
            })
            .collect();
        frames.push(Frame {
            name,
            size,
            align,
            fields,
        });
    }
    frames
}

/// A field's type as the document writes it.
trait Documented {
    const TYPE: &'static str;
}

impl Documented for u64 {
    const TYPE: &'static str = "u64";
}
impl Documented for u32 {
    const TYPE: &'static str = "u32";
}
impl Documented for f64 {
    const TYPE: &'static str = "f64";
}
impl Documented for [f64; 3] {
    const TYPE: &'static str = "f64[3]";
}
impl Documented for [u8; 32] {
    const TYPE: &'static str = "u8[32]";
}

/// The size and documented type of the field `f` picks out of a `T`.
fn field<T, F: Documented>(_: fn(&T) -> &F) -> (usize, String) {
    (size_of::<F>(), F::TYPE.to_owned())
}

/// A frame as Rust defines it: `$wire`'s type name, `$t`'s layout and fields.
macro_rules! defined {
    ($wire:ty, $t:ty: $($f:ident),*) => {
        Frame {
            // SAFETY: calling `type_name` has no precondition (only implementing it is unsafe).
            name: unsafe { <$wire as ZeroCopySend>::type_name() }.to_owned(),
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$({
                let (size, ty) = field(|s: &$t| &s.$f);
                (stringify!($f).to_owned(), offset_of!($t, $f), size, ty)
            }),*],
        }
    };
}

#[test]
#[allow(unsafe_code)]
fn every_frame_is_as_the_protocol_documents_it() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/protocol.md"))
        .expect("docs/protocol.md");
    let frames = documented(&doc);
    let ours = [
        defined!(AgentState, AgentState: x),
        defined!(StateHeaderWire, StateHeader: tick, t, formation, coupling, status, missed,
            rejected, _pad, loop_ns, published_ns, scenario_hash),
        defined!(ControlWire, Control: tick, agent, _pad, coupling, u, w, phi_min, woke_ns,
            sent_ns),
    ];
    assert_eq!(frames.len(), ours.len(), "frames documented: {frames:#?}");
    for (doc, rust) in frames.iter().zip(&ours) {
        assert_eq!(doc, rust);
    }
}
