#pragma once
/// @file
/// Layer 7 (io), internal: checks the stored form of a dataset's variable-length strings before
/// libhdf5 converts them.
///
/// A variable-length string is stored as a 16-byte reference: its length (4 bytes), the address
/// of a global heap collection and the index of an object in it; the characters are that
/// object. To read it, libhdf5 1.10.8 (H5T__conv_vlen) allocates and zeroes a buffer of the
/// declared length before it looks at the heap, and then copies the heap object's own size into
/// it. So a crafted length makes it allocate up to 4 GiB (1.8 GB measured from a 25 KB file, found
/// by fuzz/hdf5_fuzzer), and a heap object larger than the declared length writes past that
/// buffer. CheckStoredStrings reads the references and the heap objects' headers directly from
/// the file and refuses, before libhdf5 reads a character, a string longer than `max_bytes`, a
/// reference outside the file or to no object, and an object whose size is not the declared
/// length (libhdf5 writes them equal).

#include <hdf5.h>

#include <cstddef>
#include <string>

namespace atc::io {

/// dataset: an open dataset of n variable-length strings (any rank; n its number of elements), of
/// the file `file`. Its layout must be contiguous (as atc and h5py write it); a compact or chunked
/// string dataset is refused (its references are not reachable without libhdf5's conversion).
/// Throws FileError naming `what`.
void CheckStoredStrings(hid_t file, hid_t dataset, size_t n, size_t max_bytes, const std::string& what);

/// The same for the attribute `name` of `object`, holding n variable-length strings: its stored
/// form is read from the object's header (version 1 or 2, continuation blocks included). An
/// attribute in dense storage or stored as a shared message is refused (atc and h5py write neither).
void CheckStoredAttributeStrings(hid_t object, const char* name, size_t n, size_t max_bytes, const std::string& what);

/// The attribute messages of `object`'s header, checked before libhdf5 decodes them (H5Aexists
/// iterates and decodes every one): each names itself with a NUL-terminated name, and its name,
/// datatype and dataspace lie inside the message. A damaged message made libhdf5 read past it
/// (heap-buffer-overflow in H5O__msg_iterate_real and H5MM_strdup, found by hdf5_fuzzer).
void CheckAttributeMessages(hid_t object, const std::string& what);

}  // namespace atc::io
