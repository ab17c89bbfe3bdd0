//! Integration tests of the wire types: the live frame codec against its document and
//! random input, and the comparison tables with their renderings.

mod live;
mod table;
