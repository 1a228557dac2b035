//! Positions in text, for errors that name the line of a file (scenario files, `agent.toml`).

/// 1-based line and column (in characters) of a byte offset into `text`; an offset past the end
/// or inside a character counts as the end of the text.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_columns_count_from_one_and_columns_in_characters() {
        let text = "a = 1\nµ = 2\n";
        assert_eq!(line_column(text, 0), (1, 1));
        assert_eq!(line_column(text, 6), (2, 1));
        // "µ" is two bytes: the space after it is the second character.
        assert_eq!(line_column(text, 8), (2, 2));
        assert_eq!(line_column(text, 1_000), (3, 1));
    }
}
