// Empty: the target exists to build the precompiled header that every test
// file reuses (tests/CMakeLists.txt).
