//! Reading recordings back: what entities a recording holds, and how many rows of each
//! component, as the viewer would load them.

use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::Path;

use re_chunk::Chunk;
use re_chunk::external::arrow::array::Array as _;
use re_chunk::external::re_log_types::{LogMsg, StoreKind};

/// The data store of a recording (blueprints left out), per entity path.
#[derive(Debug, Default)]
pub struct Contents {
    /// `entity path → component → rows logged on the timeline` (static rows excluded).
    pub rows: BTreeMap<String, BTreeMap<String, usize>>,
    /// `entity path → component → static rows`.
    pub statics: BTreeMap<String, BTreeMap<String, usize>>,
    /// Every text of `TextLog` and `StateChange` rows, per entity path, in logging order.
    pub texts: BTreeMap<String, Vec<String>>,
}

impl Contents {
    pub fn from_messages(messages: impl IntoIterator<Item = LogMsg>) -> Contents {
        let mut contents = Contents::default();
        for msg in messages {
            let LogMsg::ArrowMsg(store, arrow) = msg else { continue };
            if store.kind() != StoreKind::Recording {
                continue;
            }
            let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk the SDK wrote decodes");
            contents.add(&chunk);
        }
        contents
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
            *components.entry(name).or_default() += rows;
        }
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
