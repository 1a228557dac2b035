//! Reading recordings back: what entities a recording holds, and how many rows of each
#![allow(dead_code)] // each test binary uses a part of it
//! component, as the viewer would load them.

use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::Path;

use re_chunk::Chunk;
use re_chunk::external::arrow::array::Array as _;
use re_chunk::external::re_log_types::{LogMsg, StoreKind, TimelineName};

/// The data store of a recording (blueprints left out), per entity path.
#[derive(Debug, Default)]
pub struct Contents {
    /// `entity path → component → rows logged on the timeline` (static rows excluded).
    pub rows: BTreeMap<String, BTreeMap<String, usize>>,
    /// `entity path → component → static rows`.
    pub statics: BTreeMap<String, BTreeMap<String, usize>>,
    /// Every text of `TextLog` and `StateChange` rows, per entity path, in logging order.
    pub texts: BTreeMap<String, Vec<String>>,
    /// Every `Scalars` row per entity path, in logging order: its `common_time` (ns) and values.
    pub scalars: BTreeMap<String, Vec<(i64, Vec<f64>)>>,
    /// Every `StateChange` row per entity path, in logging order: its `common_time` (ns) and state.
    pub states: BTreeMap<String, Vec<(i64, String)>>,
    /// The views of the recording's blueprint.
    pub views: Vec<View>,
}

/// One view of a blueprint, as the viewer reads it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct View {
    /// `TimeSeries`, `StateTimeline`, `3D`, `TextLog`, …
    pub class: String,
    pub name: String,
    pub origin: String,
}

impl Contents {
    pub fn from_messages(messages: impl IntoIterator<Item = LogMsg>) -> Contents {
        let mut contents = Contents::default();
        for msg in messages {
            let LogMsg::ArrowMsg(store, arrow) = msg else { continue };
            let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk the SDK wrote decodes");
            match store.kind() {
                StoreKind::Recording => contents.add(&chunk),
                StoreKind::Blueprint => contents.add_blueprint(&chunk),
            }
        }
        contents
    }

    fn add_blueprint(&mut self, chunk: &Chunk) {
        let text = |name: &str| -> Option<String> {
            let (component, _) = chunk.components().iter().find(|(c, _)| **c == name)?;
            let text = chunk.iter_slices::<String>(*component).next()?.first()?.to_string();
            Some(text)
        };
        if let Some(class) = text("ViewBlueprint:class_identifier") {
            self.views.push(View {
                class,
                name: text("ViewBlueprint:display_name").unwrap_or_default(),
                origin: text("ViewBlueprint:space_origin").unwrap_or_default(),
            });
        }
    }

    pub fn from_file(path: &Path) -> Contents {
        let file = std::fs::File::open(path).expect("recording exists");
        let messages = re_log_encoding::DecoderApp::decode_lazy(BufReader::new(file))
            .map(|msg| msg.expect("recording decodes"));
        Contents::from_messages(messages)
    }

    fn add(&mut self, chunk: &Chunk) {
        let entity = chunk.entity_path().to_string();
        let table = if chunk.is_static() { &mut self.statics } else { &mut self.rows };
        let components = table.entry(entity.clone()).or_default();
        for (component, column) in chunk.components().iter() {
            let rows = (0..chunk.num_rows()).filter(|&i| column.list_array.is_valid(i)).count();
            let name = component.to_string();
            if matches!(name.as_str(), "TextLog:text" | "StateChange:state") {
                let texts = self.texts.entry(entity.clone()).or_default();
                for slice in chunk.iter_slices::<String>(*component) {
                    texts.extend(slice.iter().map(|s| s.to_string()));
                }
            }
            let times =
                chunk.timelines().get(&TimelineName::from_static_str("common_time")).map(|c| c.times_raw());
            let time = |row: usize| times.and_then(|t| t.get(row).copied()).unwrap_or(i64::MIN);
            if !chunk.is_static() && name == "Scalars:scalars" {
                let rows = self.scalars.entry(entity.clone()).or_default();
                for (row, values) in chunk.iter_slices::<f64>(*component).enumerate() {
                    rows.push((time(row), values.to_vec()));
                }
            }
            if !chunk.is_static() && name == "StateChange:state" {
                let rows = self.states.entry(entity.clone()).or_default();
                for (row, slice) in chunk.iter_slices::<String>(*component).enumerate() {
                    rows.extend(slice.iter().map(|s| (time(row), s.to_string())));
                }
            }
            *components.entry(name).or_default() += rows;
        }
    }

    /// The `Scalars` rows at `entity`: (common time, ns; values).
    #[track_caller]
    pub fn scalars(&self, entity: &rerun::EntityPath) -> &[(i64, Vec<f64>)] {
        self.scalars.get(&entity.to_string()).map_or(&[], Vec::as_slice)
    }

    /// The `StateChange` rows at `entity`: (common time, ns; state).
    #[track_caller]
    pub fn states(&self, entity: &rerun::EntityPath) -> &[(i64, String)] {
        self.states.get(&entity.to_string()).map_or(&[], Vec::as_slice)
    }

    /// The view of the blueprint named `name`.
    #[track_caller]
    pub fn view(&self, name: &str) -> &View {
        self.views
            .iter()
            .find(|v| v.name == name)
            .unwrap_or_else(|| panic!("no view {name:?} in {:#?}", self.views))
    }

    /// Rows of `component` (e.g. `"Transform3D:translation"`) logged on the timeline at `entity`.
    #[track_caller]
    pub fn count(&self, entity: &rerun::EntityPath, component: &str) -> usize {
        self.rows.get(&entity.to_string()).and_then(|c| c.get(component)).copied().unwrap_or(0)
    }

    #[track_caller]
    pub fn texts(&self, entity: &rerun::EntityPath) -> &[String] {
        self.texts.get(&entity.to_string()).map_or(&[], Vec::as_slice)
    }
}

/// Checks `path` with the stock viewer's own reader: `rerun rrd verify` (rerun-sdk 0.36.3, the
/// SDK's version, in the interpreter `ULTRASPOT_PYTHON` names; `bash .ci/test` installs it).
#[track_caller]
pub fn verify_with_rerun(path: &Path) {
    let python = std::env::var("ULTRASPOT_PYTHON").unwrap_or_else(|_| "python3".into());
    let version = std::process::Command::new(&python).args(["-m", "rerun", "--version"]).output();
    assert!(
        version
            .as_ref()
            .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("0.36.3")),
        "{python} has no rerun 0.36.3 CLI: install it with `pip install rerun-sdk==0.36.3` and set \
         ULTRASPOT_PYTHON to that interpreter (`bash .ci/test` does both)"
    );
    let out = std::process::Command::new(&python)
        .args(["-m", "rerun", "rrd", "verify"])
        .arg(path)
        .output()
        .expect("the rerun CLI runs");
    assert!(
        out.status.success(),
        "rerun rrd verify {}: {}{}",
        path.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
