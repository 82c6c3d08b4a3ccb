use std::path::PathBuf;

/// Everything that can go wrong reading or writing lane maps.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    /// Reading a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The XML is not well formed (truncated, bad syntax).
    #[error("{context}: XML error: {source}")]
    Xml {
        /// The file.
        context: String,
        /// The cause, with line and column.
        source: roxmltree::Error,
    },
    /// The JSON is not well formed.
    #[error("{context}: JSON error at line {line}, column {column}: {source}")]
    Json {
        /// The file.
        context: String,
        /// Line.
        line: usize,
        /// Column.
        column: usize,
        /// The cause.
        source: serde_json::Error,
    },
    /// An element is missing something or holds an invalid value.
    #[error("{context}: {element}{}: {reason}", at_line(*line))]
    Element {
        /// The file.
        context: String,
        /// The element, with its id (for example `lanelet 290`).
        element: String,
        /// Line of the element in the file (0 when unknown).
        line: u32,
        /// What is wrong.
        reason: String,
    },
    /// A reference to an element that does not exist.
    #[error("{context}: {element} refers to {missing}, which does not exist")]
    DanglingReference {
        /// The file.
        context: String,
        /// The referring element.
        element: String,
        /// The missing element.
        missing: String,
    },
    /// The successor relation has a cycle.
    #[error("{context}: successors form a cycle through {element}")]
    SuccessorCycle {
        /// The file.
        context: String,
        /// An element on the cycle.
        element: String,
    },
    /// A file's format cannot be told, or a side file (exiD's `config.yaml`) is malformed.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A Lanelet2 origin off the globe (see [`check_origin`](crate::check_origin)).
    #[error(
        "origin lat {lat}, lon {lon} is not on the globe UTM covers (latitude -80 to 84, longitude -180 to 180)"
    )]
    Origin {
        /// Latitude (degrees).
        lat: f64,
        /// Longitude (degrees).
        lon: f64,
    },
    /// Assembling boundaries into a lane graph failed.
    #[error("{}", with_context(context, source))]
    Graph {
        /// The file.
        context: String,
        /// The cause.
        source: dagmap_graph::GraphError,
    },
}

/// `Result` with [`MapError`].
pub type Result<T, E = MapError> = std::result::Result<T, E>;

/// Read a whole map file, naming it in the error.
pub(crate) fn read_text(path: &std::path::Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| MapError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Parse XML, naming the file in the error.
pub(crate) fn parse_xml<'a>(text: &'a str, context: &str) -> Result<roxmltree::Document<'a>> {
    roxmltree::Document::parse(text).map_err(|source| MapError::Xml {
        context: context.to_owned(),
        source,
    })
}

/// An error about one XML element, with its line in the file.
pub(crate) fn element_error(
    doc: &roxmltree::Document<'_>,
    context: &str,
    element: String,
    node: roxmltree::Node<'_, '_>,
    reason: String,
) -> MapError {
    MapError::Element {
        context: context.to_owned(),
        element,
        line: doc.text_pos_at(node.range().start).row,
        reason,
    }
}

/// `context: source`, unless the source's message already starts with the context (the
/// GeoJSON reader's errors name their file themselves).
fn with_context(context: &str, source: &dagmap_graph::GraphError) -> String {
    let text = source.to_string();
    if !context.is_empty() && text.starts_with(context) {
        text
    } else {
        format!("{context}: {text}")
    }
}

/// ` (line N)`, or nothing when the line is unknown (0).
fn at_line(line: u32) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(" (line {line})")
    }
}
