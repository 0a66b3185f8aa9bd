//! The shape checks every backend runs before it touches memory or records a dispatch.

use crate::error::{Error, Result};

/// Checks that a view lies inside its buffer and has the length an op expects.
pub(crate) fn check_view(
    op: &'static str,
    what: &str,
    off: usize,
    len: usize,
    buf_len: usize,
    want: usize,
) -> Result<()> {
    if len != want {
        return Err(Error::shape(op, format!("{what} has {len} elements, expected {want}")));
    }
    if off.checked_add(len).is_none_or(|end| end > buf_len) {
        return Err(Error::shape(
            op,
            format!("{what} view [{off}, {off}+{len}) exceeds its buffer of {buf_len}"),
        ));
    }
    Ok(())
}

/// `gather_rows` needs at least one filled row, all inside the source view.
pub(crate) fn check_gather(filled: usize, cols: usize, src_len: usize) -> Result<()> {
    if filled == 0 || filled * cols > src_len {
        return Err(Error::shape(
            "gather_rows",
            format!("cannot sample from {filled} rows of {cols} in a view of {src_len}"),
        ));
    }
    Ok(())
}

/// `copy_cols`'s column ranges must lie inside both row lengths.
pub(crate) fn check_columns(
    width: usize,
    src_cols: usize,
    src_col: usize,
    dst_cols: usize,
    dst_col: usize,
) -> Result<()> {
    if src_col + width > src_cols || dst_col + width > dst_cols {
        return Err(Error::shape(
            "copy_cols",
            format!("columns {src_col}+{width} of {src_cols} → {dst_col}+{width} of {dst_cols}"),
        ));
    }
    Ok(())
}
