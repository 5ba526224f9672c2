//! raycast: to be written.
