//! Integration tests of the wire types: the live frame codec against its document and
//! random input.

mod live;
