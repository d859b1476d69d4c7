using System.Collections.Generic;
using System.Globalization;
using System.IO;
using Newtonsoft.Json;

namespace Bcssn.Sim.Protocol
{
    /// <summary>Something that writes itself as one JSON object, field by field, in the Python model's field order.</summary>
    public interface IWireObject
    {
        /// <summary>Writes every field (None/null fields are omitted, as Python's exclude_none).</summary>
        void WriteFields(WireWriter writer);
    }

    /// <summary>
    /// Writes a message body as compact JSON spelled exactly as Python's <c>json.dumps(separators=(",", ":"))</c>,
    /// and collects array fields into the header's arrays table. Keeps the dotted path of the field being
    /// written so that a NaN is reported as, e.g., "agents.1.x_m".
    /// </summary>
    public sealed class WireWriter
    {
        private readonly JsonTextWriter json;
        private readonly List<WireArray> arrays;
        private readonly List<string> path = new List<string>();

        internal WireWriter(TextWriter text, List<WireArray> arrays)
        {
            json = new JsonTextWriter(text) { Formatting = Formatting.None };
            this.arrays = arrays;
        }

        internal JsonTextWriter Json { get { return json; } }

        /// <summary>A finite double in Python's repr spelling.</summary>
        /// <exception cref="ProtocolException">NonFinite, when the value is NaN or infinity.</exception>
        public void Number(string name, double value)
        {
            Name(name);
            path.Add(name);
            NumberValue(value);
            path.RemoveAt(path.Count - 1);
        }

        /// <summary>A finite double, omitted when null.</summary>
        public void OptionalNumber(string name, double? value)
        {
            if (value.HasValue) Number(name, value.Value);
        }

        /// <summary>An integer.</summary>
        public void Integer(string name, long value)
        {
            Name(name);
            json.WriteRawValue(value.ToString(CultureInfo.InvariantCulture));
        }

        /// <summary>An integer, omitted when null.</summary>
        public void OptionalInteger(string name, long? value)
        {
            if (value.HasValue) Integer(name, value.Value);
        }

        /// <summary>A string (ASCII-escaped like Python's ensure_ascii).</summary>
        /// <exception cref="ProtocolException">Invalid, when the string is null.</exception>
        public void Text(string name, string value)
        {
            if (value == null) throw new ProtocolException(ErrorCode.Invalid, "a required text field is null", FieldPath(name));
            Name(name);
            json.WriteRawValue(PythonJson.QuoteString(value));
        }

        /// <summary>A string, omitted when null.</summary>
        public void OptionalText(string name, string value)
        {
            if (value != null) Text(name, value);
        }

        /// <summary>An enum as its snake_case wire string.</summary>
        public void Enum<T>(string name, T value) where T : struct
        {
            Text(name, WireEnum.ToWire(value));
        }

        /// <summary>A nested object.</summary>
        public void Object(string name, IWireObject value)
        {
            if (value == null) throw new ProtocolException(ErrorCode.Invalid, "a required object field is null", FieldPath(name));
            Name(name);
            Nested(name, value);
        }

        /// <summary>A nested object, omitted when null.</summary>
        public void OptionalObject(string name, IWireObject value)
        {
            if (value != null) Object(name, value);
        }

        /// <summary>A list of nested objects (null writes an empty list).</summary>
        public void Objects<T>(string name, IList<T> values) where T : IWireObject
        {
            Name(name);
            json.WriteStartArray();
            path.Add(name);
            for (int i = 0; values != null && i < values.Count; i++)
                Nested(i.ToString(CultureInfo.InvariantCulture), values[i]);
            path.RemoveAt(path.Count - 1);
            json.WriteEndArray();
        }

        /// <summary>A list of strings (null writes an empty list).</summary>
        public void Texts(string name, IList<string> values)
        {
            Name(name);
            json.WriteStartArray();
            foreach (string value in values ?? new string[0])
                json.WriteRawValue(PythonJson.QuoteString(value));
            json.WriteEndArray();
        }

        /// <summary>A list of numbers (null writes an empty list).</summary>
        public void Numbers(string name, IList<double> values)
        {
            Name(name);
            path.Add(name);
            WriteNumbers(values ?? new double[0]);
            path.RemoveAt(path.Count - 1);
        }

        /// <summary>A point as [x, y, z].</summary>
        public void Point(string name, Point3 point)
        {
            Numbers(name, new[] { point.X, point.Y, point.Z });
        }

        /// <summary>A list of points, each [x, y, z] (e.g. the rows of a rotation matrix).</summary>
        public void Points(string name, IList<Point3> points)
        {
            var rows = new List<double[]>();
            foreach (Point3 p in points) rows.Add(new[] { p.X, p.Y, p.Z });
            Rows(name, rows);
        }

        /// <summary>A polyline as [[x, y], ...].</summary>
        public void Polyline(string name, IList<Point2> points)
        {
            Rows(name, AsRows(points));
        }

        /// <summary>A list of polylines or polygons as [[[x, y], ...], ...].</summary>
        public void Polylines(string name, IList<List<Point2>> polylines)
        {
            Name(name);
            json.WriteStartArray();
            path.Add(name);
            for (int i = 0; polylines != null && i < polylines.Count; i++)
            {
                path.Add(i.ToString(CultureInfo.InvariantCulture));
                WriteRows(AsRows(polylines[i]));
                path.RemoveAt(path.Count - 1);
            }
            path.RemoveAt(path.Count - 1);
            json.WriteEndArray();
        }

        /// <summary>An array field: its bytes go to the tail, the body gets {"$array": index}. Omitted when null.</summary>
        public void OptionalArray(string name, WireArray array)
        {
            if (array == null) return;
            Name(name);
            json.WriteStartObject();
            json.WritePropertyName("$array");
            json.WriteRawValue(arrays.Count.ToString(CultureInfo.InvariantCulture));
            json.WriteEndObject();
            arrays.Add(array);
        }

        /// <summary>A map from enum keys (wire strings) to counts, keys in enum declaration order.</summary>
        public void CountsByEnum<T>(string name, IDictionary<T, long> counts) where T : struct
        {
            Name(name);
            json.WriteStartObject();
            foreach (T key in System.Enum.GetValues(typeof(T)))
            {
                long count;
                if (counts != null && counts.TryGetValue(key, out count))
                {
                    json.WritePropertyName(WireEnum.ToWire(key));
                    json.WriteRawValue(count.ToString(CultureInfo.InvariantCulture));
                }
            }
            json.WriteEndObject();
        }

        internal void Nested(string name, IWireObject value)
        {
            path.Add(name);
            json.WriteStartObject();
            value.WriteFields(this);
            json.WriteEndObject();
            path.RemoveAt(path.Count - 1);
        }

        private void Rows(string name, List<double[]> rows)
        {
            Name(name);
            path.Add(name);
            WriteRows(rows);
            path.RemoveAt(path.Count - 1);
        }

        private void WriteRows(List<double[]> rows)
        {
            json.WriteStartArray();
            for (int i = 0; i < rows.Count; i++)
            {
                path.Add(i.ToString(CultureInfo.InvariantCulture));
                WriteNumbers(rows[i]);
                path.RemoveAt(path.Count - 1);
            }
            json.WriteEndArray();
        }

        private void WriteNumbers(IList<double> values)
        {
            json.WriteStartArray();
            for (int i = 0; i < values.Count; i++)
            {
                path.Add(i.ToString(CultureInfo.InvariantCulture));
                NumberValue(values[i]);
                path.RemoveAt(path.Count - 1);
            }
            json.WriteEndArray();
        }

        private static List<double[]> AsRows(IList<Point2> points)
        {
            var rows = new List<double[]>();
            foreach (Point2 p in points ?? new Point2[0]) rows.Add(new[] { p.X, p.Y });
            return rows;
        }

        private void NumberValue(double value)
        {
            if (double.IsNaN(value) || double.IsInfinity(value))
                throw new ProtocolException(ErrorCode.NonFinite, "value is " + value.ToString(CultureInfo.InvariantCulture), string.Join(".", path.ToArray()));
            json.WriteRawValue(PythonJson.FormatDouble(value));
        }

        private void Name(string name)
        {
            json.WritePropertyName(name);
        }

        private string FieldPath(string name)
        {
            var parts = new List<string>(path) { name };
            return string.Join(".", parts.ToArray());
        }
    }
}
